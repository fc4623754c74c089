//! The LED-database kill harness, shared by `tests/site.rs` (a short run) and
//! `examples/led_store_kill.rs` (the 1,000-kill figure): a child process saves ever better LED
//! maps into a site's store in a loop; the parent kills it with SIGKILL at random moments and
//! checks after every kill that the current map loads (format, checksum, identity, size) and is
//! no worse than the one before the kill (its error against the maps' truth no larger, its
//! generation no older).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use hiball::ceiling::Ceiling;
use hiball::filter::LedDatabase;
use hiball::identity::FileIdentity;
use hiball::site::{LedStore, LedStoreOptions, Offer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The environment variable that makes a process the saving child (its value: the site dir).
pub const CHILD_ENV: &str = "HIBALL_KILL_CHILD_DIR";

fn ceiling() -> Ceiling {
    Ceiling::unc_default()
}

fn identity() -> FileIdentity {
    FileIdentity::for_ceiling(&ceiling(), Some(7))
}

/// The "true" LED positions the maps converge to: design plus 3 mm per axis (fixed seed).
fn truth(c: &Ceiling) -> Vec<nalgebra::Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    c.leds().iter().map(|l| l.position_m.coords + nalgebra::Vector3::new(rng.gen_range(-3e-3..3e-3), rng.gen_range(-3e-3..3e-3), rng.gen_range(-3e-3..3e-3))).collect()
}

/// Generation `g`'s map: each LED `truth + (design − truth)·0.98^g`, covariance shrinking.
fn map(c: &Ceiling, t: &[nalgebra::Vector3<f64>], g: u32) -> LedDatabase {
    let design: Vec<_> = c.leds().iter().map(|l| l.position_m).collect();
    let mut db = LedDatabase::from_design(&design, 5e-3).unwrap();
    let k = 0.98f64.powi(g as i32);
    let var = 25e-6 * 0.99f64.powi(g as i32);
    for (i, tr) in t.iter().enumerate() {
        let e = db.get_mut(i).unwrap();
        e.position_m = tr + (design[i].coords - tr) * k;
        e.covariance_m2 = nalgebra::Matrix3::identity() * var;
        e.updates = g;
    }
    db
}

/// RMS error of a map against the truth, metres.
fn rms_error(db: &LedDatabase, t: &[nalgebra::Vector3<f64>]) -> f64 {
    (db.leds().iter().zip(t).map(|(l, tr)| (l.position_m - tr).norm_squared()).sum::<f64>() / t.len() as f64).sqrt()
}

/// The child: open the store in `dir` and save generation after generation, forever.
pub fn child_loop(dir: &Path) -> ! {
    let c = ceiling();
    let t = truth(&c);
    let mut store = LedStore::open(dir, LedStoreOptions { history: 3, ..LedStoreOptions::default() }, identity(), c.len()).expect("open store");
    let mut g = store.current().map(|d| d.leds()[0].updates).unwrap_or(0);
    // Tell the parent the store is open: its kill clock starts now, so kills land among saves.
    {
        use std::io::Write;
        let mut out = std::io::stdout();
        let _ = writeln!(out, "ready");
        let _ = out.flush();
    }
    loop {
        g += 1;
        match store.offer(&map(&c, &t, g), &[]).expect("offer") {
            Offer::Saved { .. } => {}
            other => panic!("generation {g}: {other:?}"),
        }
    }
}

/// What a kill run found.
#[derive(Debug, Default)]
pub struct KillReport {
    /// Kills made.
    pub kills: usize,
    /// ... of which landed while a temporary file was being written (one was left behind).
    pub mid_write: usize,
    /// Kills after which the current map loaded and was no worse than before.
    pub ok: usize,
    /// The newest generation seen.
    pub last_generation: u32,
    /// What went wrong, per failed kill.
    pub failures: Vec<String>,
}

/// Run `kills` kill cycles of the child started as `exe args` (with [`CHILD_ENV`] set to
/// `dir`), killed a random 0-100 ms (seeded by `seed`) after it says its store is open.
pub fn run_kills(exe: &Path, args: &[&str], dir: &Path, kills: usize, seed: u64) -> KillReport {
    let c = ceiling();
    let t = truth(&c);
    let id = identity();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut report = KillReport::default();
    let mut before: Option<(u32, f64)> = None;
    let current = dir.join("leds.json");
    for k in 0..kills {
        let mut child = Command::new(exe).args(args).env(CHILD_ENV, dir).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::null()).spawn().expect("spawn child");
        // Wait for "ready" (the test harness may print its own lines first), then kill at a
        // random moment within the next ~3 saves.
        {
            use std::io::BufRead;
            let mut lines = std::io::BufReader::new(child.stdout.take().expect("child stdout")).lines();
            while let Some(Ok(l)) = lines.next() {
                if l.trim_end().ends_with("ready") {
                    break;
                }
            }
            std::thread::sleep(Duration::from_micros(rng.gen_range(0..100_000)));
            drop(lines);
        }
        child.kill().expect("SIGKILL");
        let _ = child.wait();
        report.kills += 1;
        let stray = std::fs::read_dir(dir).unwrap().flatten().any(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            || std::fs::read_dir(dir.join("leds.history")).map(|r| r.flatten().any(|e| e.file_name().to_string_lossy().contains(".tmp-"))).unwrap_or(false);
        if stray {
            report.mid_write += 1;
        }
        if !current.exists() {
            if before.is_some() {
                report.failures.push(format!("kill {k}: the current map disappeared"));
            } else {
                report.ok += 1; // killed before the first save: no map before, none after
            }
            continue;
        }
        let text = match std::fs::read_to_string(&current) {
            Ok(t) => t,
            Err(e) => {
                report.failures.push(format!("kill {k}: {e}"));
                continue;
            }
        };
        match LedDatabase::from_json_for(&text, "leds.json", &id, Some(c.len())) {
            Ok((db, _)) => {
                let g = db.leds()[0].updates;
                let err = rms_error(&db, &t);
                match before {
                    Some((g0, e0)) if g < g0 || err > e0 => report.failures.push(format!("kill {k}: generation {g} (error {:.4} mm) after {g0} ({:.4} mm)", err * 1e3, e0 * 1e3)),
                    _ => report.ok += 1,
                }
                before = Some((g, err));
                report.last_generation = g;
            }
            Err(e) => report.failures.push(format!("kill {k}: the current map does not load: {e}")),
        }
    }
    report
}
