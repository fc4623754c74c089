//! The statistics table of the motion paths (`hiball::motion`'s module docs): speed, turn rate
//! and height of the built-in paths, seeds 1–3, and of the real recorded paths in the shared
//! `motion/` folder, measured with `motion_stats` (paper §6.2.2). An ignored test that prints:
//! `cargo test --release -p hiball-eval --test motion_figures print_stats_table -- --ignored --nocapture`.

use hiball::motion::{generated_path, motion_stats, read_tum, Room, GENERATED_PATH_NAMES};

/// The floor of the module docs' table: 5 m × 8 m under a 2.9 m ceiling.
fn lab() -> Room {
    Room::centred([3.0, 4.0], [5.0, 8.0], 2.9)
}

/// The project's read-only `shared/` folder: beside the repository (as CI lays it out), else
/// `/work/shared`. `None` when neither exists.
fn shared_dir(sub: &str) -> Option<std::path::PathBuf> {
    let beside = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared").join(sub);
    [beside, std::path::PathBuf::from("/work/shared").join(sub)].into_iter().find(|p| p.is_dir())
}

#[test]
#[ignore]
fn print_stats_table() {
    for name in GENERATED_PATH_NAMES {
        for seed in 1..=3 {
            let s = motion_stats(&generated_path(name, 120.0, seed, &lab()).unwrap()).unwrap();
            println!(
                "{name:10} seed {seed}: speed {:.2} / {:.2} m/s, turn {:.0} / {:.0} deg/s, height {:.2}–{:.2} m",
                s.speed_rms_m_s, s.speed_max_m_s, s.turn_rate_rms_deg_s, s.turn_rate_max_deg_s, s.height_min_m, s.height_max_m
            );
        }
    }
    let dir = shared_dir("motion").unwrap_or_default();
    if let Ok(entries) = std::fs::read_dir(&dir) {
        let mut names: Vec<_> = entries.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "tum")).collect();
        names.sort();
        for p in names {
            let s = motion_stats(&read_tum(&p).unwrap()).unwrap();
            println!(
                "{:24}: speed {:.2} / {:.2} m/s, turn {:.0} / {:.0} deg/s, height {:.2}–{:.2} m, {} drop-outs, {:.0} s at {:.0} Hz",
                p.file_name().unwrap().to_string_lossy(), s.speed_rms_m_s, s.speed_max_m_s, s.turn_rate_rms_deg_s,
                s.turn_rate_max_deg_s, s.height_min_m, s.height_max_m, s.drop_outs, s.duration_s, s.rate_hz
            );
        }
    }
}
