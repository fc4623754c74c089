//! The LED-database store under SIGKILL: a child process saves ever better maps in a loop, this
//! process kills it at random moments and checks after every kill that the current map loads and
//! is no worse than before (the harness: `tests/support/kill_saver.rs`).
//!
//!     cargo run --release -p hiball-eval --example led_store_kill -- [KILLS] [SEED]
//!
//! Prints the number of kills, how many landed mid-write, and how many left a good map.

#[path = "../../hiball-core/tests/support/kill_saver.rs"]
mod kill_saver;

fn main() {
    if let Ok(dir) = std::env::var(kill_saver::CHILD_ENV) {
        kill_saver::child_loop(std::path::Path::new(&dir));
    }
    let args: Vec<String> = std::env::args().collect();
    let kills: usize = args.get(1).map(|s| s.parse().expect("KILLS must be a number")).unwrap_or(1000);
    let seed: u64 = args.get(2).map(|s| s.parse().expect("SEED must be a number")).unwrap_or(1);
    let dir = std::env::temp_dir().join(format!("hiball-led-kill-{}-{seed}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let exe = std::env::current_exe().expect("own path");
    let started = std::time::Instant::now();
    let r = kill_saver::run_kills(&exe, &[], &dir, kills, seed);
    println!(
        "{} kills ({} mid-write): {} left a current map that loads and is no worse than before; {} failures; last generation {}; {:.1} s",
        r.kills, r.mid_write, r.ok, r.failures.len(), r.last_generation, started.elapsed().as_secs_f64()
    );
    for f in r.failures.iter().take(10) {
        println!("  {f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    std::process::exit(if r.failures.is_empty() { 0 } else { 1 });
}
