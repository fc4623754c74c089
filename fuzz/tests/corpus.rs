//! Every fuzz target run over its corpus (`fuzz/corpus/TARGET/`): the seeds and every input
//! that once crashed a target stay here as a regression check, with stable Rust and no
//! libFuzzer.

use std::path::PathBuf;

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).map(|e| e.unwrap().path()).filter(|p| p.is_file()).collect();
    files.sort();
    files
}

#[test]
fn every_target_runs_clean_over_its_corpus() {
    let mut total = 0;
    for (name, run) in hiball_fuzz::TARGETS {
        let files = corpus(name);
        assert!(!files.is_empty(), "fuzz/corpus/{name}/ is empty");
        for f in files {
            let data = std::fs::read(&f).unwrap();
            let r = std::panic::catch_unwind(|| run(&data));
            assert!(r.is_ok(), "fuzz target {name} panics on {}", f.display());
            total += 1;
        }
    }
    assert!(total >= hiball_fuzz::TARGETS.len());
}
