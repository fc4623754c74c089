//! Sites: `site.toml` parsing and its errors (file, line, key), the LED database store (history,
//! rejection of worse candidates, SIGKILL during saves), file identities.

mod support {
    pub mod kill_saver;
}

use std::path::{Path, PathBuf};

use hiball::ball::CameraModel;
use hiball::ceiling::Ceiling;
use hiball::filter::LedDatabase;
use hiball::identity::{self, FileIdentity};
use hiball::site::{LedStore, LedStoreOptions, Offer, Site};
use support::kill_saver;

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hiball-site-{tag}-{}-{:x}", std::process::id(), rand::random::<u32>()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A minimal simulated site in `dir`: the built-in lab, one ball with a pinhole camera file
/// stamped for its unit.
fn make_site(dir: &Path, extra: &str) {
    std::fs::create_dir_all(dir.join("cameras")).unwrap();
    let cam = identity::stamp_json_document(&CameraModel::pinhole(&hiball::ball::HiBall::design()).to_json(), &FileIdentity::for_unit(&identity::simulated_unit(1, 0), Some(1)), "cam").unwrap();
    std::fs::write(dir.join("cameras/head.json"), cam).unwrap();
    let toml = format!(
        "version = 1\nname = \"test\"\nlayout = \"builtin:unc\"\n\n[simulation]\nseed = 1\n\n[[ball]]\nname = \"head\"\nunit = \"sim-seed1-ball0\"\ncamera = \"cameras/head.json\"\npath = \"walk\"\n{extra}"
    );
    std::fs::write(dir.join("site.toml"), toml).unwrap();
}

fn load_err(dir: &Path) -> String {
    Site::load(dir).unwrap_err().to_string()
}

#[test]
fn a_good_site_loads_with_its_options() {
    let d = scratch("good");
    make_site(&d, "\n[server]\nvrpn_port = 4000\n\n[tracker]\nled_sigma_m = 0.004\n\n[tracker.lock]\nnis_window = 64\n\n[leds]\nsave_interval_s = 2.5\n");
    let s = Site::load(&d).unwrap();
    assert_eq!(s.balls.len(), 1);
    assert_eq!(s.server.vrpn_port, 4000);
    assert_eq!(s.server.http_port, hiball::server::DEFAULT_HTTP_PORT, "the site's server defaults are the server's");
    assert_eq!(hiball::site::ServerOptions::default().vrpn_port, hiball::server::DEFAULT_PORT);
    assert_eq!(s.tracker.led_sigma_m, 0.004);
    assert_eq!(s.tracker.lock.nis_window, 64);
    // Keys not given keep their defaults.
    assert_eq!(s.tracker.filter, hiball::tracker::TrackerConfig::default().filter);
    assert_eq!(s.leds.save_interval_s, 2.5);
    assert_eq!(s.identity.layout_digest.as_deref(), Some(identity::layout_digest(&Ceiling::unc_default()).as_str()));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn every_bad_site_file_names_the_file_the_line_and_the_key() {
    let site_toml = |d: &Path| d.join("site.toml").display().to_string();
    // A typo'd key.
    let d = scratch("typo");
    make_site(&d, "\n[server]\nvrpn_prot = 4000\n");
    let e = load_err(&d);
    assert!(e.starts_with(&format!("{}:15:", site_toml(&d))) && e.contains("vrpn_prot"), "{e}");
    // A typo'd key inside [tracker].
    make_site(&d, "\n[tracker.lock]\nnis_windw = 3\n");
    let e = load_err(&d);
    assert!(e.starts_with(&format!("{}:15:", site_toml(&d))) && e.contains("nis_windw"), "{e}");
    // A wrong type.
    make_site(&d, "\n[server]\nvrpn_port = \"x\"\n");
    let e = load_err(&d);
    assert!(e.starts_with(&format!("{}:15:", site_toml(&d))), "{e}");
    // A missing calibration.
    make_site(&d, "");
    std::fs::remove_file(d.join("cameras/head.json")).unwrap();
    let e = load_err(&d);
    assert!(e.starts_with(&format!("{}:11:", site_toml(&d))) && e.contains("camera") && e.contains("does not exist"), "{e}");
    // A calibration for another ball.
    make_site(&d, "");
    let other = identity::stamp_json_document(&CameraModel::pinhole(&hiball::ball::HiBall::design()).to_json(), &FileIdentity::for_unit("sim-seed2-ball0", Some(2)), "cam").unwrap();
    std::fs::write(d.join("cameras/head.json"), other).unwrap();
    let e = load_err(&d);
    assert!(e.contains(&site_toml(&d)) && e.contains("sim-seed2-ball0") && e.contains("camera"), "{e}");
    // A calibration file that is not one.
    make_site(&d, "");
    std::fs::write(d.join("cameras/head.json"), "{\"format\": \"hiball-camera-model\", \"version\": 1, \"views\": [").unwrap();
    let e = load_err(&d);
    assert!(e.contains("cameras/head.json"), "{e}");
    // A truncated LED database.
    make_site(&d, "");
    let mut db = LedDatabase::from_design(&Ceiling::unc_default().leds().iter().map(|l| l.position_m).collect::<Vec<_>>(), 5e-3).unwrap();
    db.set_identity(Some(FileIdentity::for_ceiling(&Ceiling::unc_default(), Some(1))));
    let text = db.to_json();
    std::fs::write(d.join("leds.json"), &text[..text.len() / 2]).unwrap();
    let e = load_err(&d);
    assert!(e.contains("leds.json") && e.contains("truncated"), "{e}");
    // An LED database for another ceiling.
    let rect = Ceiling::rectangle(4, 4, 2.95).unwrap();
    let mut other = LedDatabase::from_design(&rect.leds().iter().map(|l| l.position_m).collect::<Vec<_>>(), 5e-3).unwrap();
    other.set_identity(Some(FileIdentity::for_ceiling(&rect, Some(1))));
    std::fs::write(d.join("leds.json"), other.to_json()).unwrap();
    let e = load_err(&d);
    assert!(e.contains("leds.json") && (e.contains("another ceiling") || e.contains("LEDs")), "{e}");
    // An LED database of another simulated seed.
    let mut seed2 = db.clone();
    seed2.set_identity(Some(FileIdentity::for_ceiling(&Ceiling::unc_default(), Some(2))));
    std::fs::write(d.join("leds.json"), seed2.to_json()).unwrap();
    let e = load_err(&d);
    assert!(e.contains("leds.json") && e.contains("seed 2"), "{e}");
    std::fs::remove_file(d.join("leds.json")).unwrap();
    // A layout file with an error: the layout's own message, naming the layout file.
    make_site(&d, "");
    let toml = std::fs::read_to_string(d.join("site.toml")).unwrap().replace("builtin:unc", "layout.toml");
    std::fs::write(d.join("site.toml"), toml).unwrap();
    std::fs::write(d.join("layout.toml"), "height_m = 2.95\n[[panel_grid]]\norigin_m = [0.0, 0.0]\ncolumns = 2\nrowz = 2\n").unwrap();
    let e = load_err(&d);
    assert!(e.contains("layout.toml:") && e.contains("rowz"), "{e}");
    // No site at all.
    let e = load_err(&d.join("nothing"));
    assert!(e.contains("nothing"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

fn unc_map(sigma_m: f64) -> LedDatabase {
    LedDatabase::from_design(&Ceiling::unc_default().leds().iter().map(|l| l.position_m).collect::<Vec<_>>(), sigma_m).unwrap()
}

#[test]
fn store_keeps_history_and_sets_worse_candidates_aside() {
    let d = scratch("store");
    let c = Ceiling::unc_default();
    let id = FileIdentity::for_ceiling(&c, Some(1));
    let opts = LedStoreOptions { history: 2, ..LedStoreOptions::default() };
    let mut store = LedStore::open(&d, opts.clone(), id.clone(), c.len()).unwrap();
    assert!(store.current().is_none());
    let mut good = unc_map(5e-3);
    assert!(matches!(store.offer(&good, &[]).unwrap(), Offer::Saved { .. }));
    assert_eq!(store.offer(&good, &[]).unwrap(), Offer::Unchanged);
    // Three refinements: small steps (1 mm against a 5 mm sigma), shrinking covariance.
    for k in 1..=3u32 {
        for i in 0..200 {
            let e = good.get_mut(i).unwrap();
            e.position_m.x += 1e-3;
            e.covariance_m2 *= 0.8;
            e.updates = k;
        }
        match store.offer(&good, &[2.0; 300]).unwrap() {
            Offer::Saved { assessment, .. } => assert_eq!(assessment.moved_past_gate, 0, "{assessment:?}"),
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(store.history().unwrap().len(), 2, "history keeps the last 2");
    let before = std::fs::read_to_string(store.path()).unwrap();
    // A corrupted candidate: 200 LEDs thrown 5 cm away.
    let mut bad = good.clone();
    for i in 0..200 {
        bad.get_mut(i).unwrap().position_m.y += 0.05;
        bad.get_mut(i).unwrap().updates += 1;
    }
    match store.offer(&bad, &[]).unwrap() {
        Offer::Rejected { path, assessment } => {
            assert!(path.file_name().unwrap().to_string_lossy().starts_with("leds.rejected-"));
            assert_eq!(assessment.moved_past_gate, 200);
            assert!(assessment.worse.unwrap().contains("covariance"));
            assert!(LedDatabase::load(&path, Some(c.len())).is_ok(), "the rejected map is kept, whole");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(std::fs::read_to_string(store.path()).unwrap(), before, "a rejected candidate never becomes current");
    // Small steps, but the readings disagree with the map: rejected on the innovations.
    let mut drifted = good.clone();
    drifted.get_mut(0).unwrap().updates += 1;
    match store.offer(&drifted, &[9.0; 300]).unwrap() {
        Offer::Rejected { assessment, .. } => assert!(assessment.worse.unwrap().contains("innovation")),
        other => panic!("{other:?}"),
    }
    // Reopened, the store loads the last good map.
    let store = LedStore::open(&d, opts, id, c.len()).unwrap();
    assert_eq!(store.current().unwrap().leds()[0].updates, 3);
    std::fs::remove_dir_all(&d).unwrap();
}

/// The saving child of the kill test (runs only when the kill test starts this binary as it).
#[test]
#[ignore = "the child process of sigkill_during_saves_never_loses_the_map"]
fn kill_child() {
    if let Ok(dir) = std::env::var(kill_saver::CHILD_ENV) {
        kill_saver::child_loop(Path::new(&dir));
    }
}

#[cfg(unix)]
#[test]
fn sigkill_during_saves_never_loses_the_map() {
    // 50 kills here; `cargo run --release -p hiball-eval --example led_store_kill -- 1000` is the
    // full figure.
    let d = scratch("kill");
    let exe = std::env::current_exe().unwrap();
    let r = kill_saver::run_kills(&exe, &["--exact", "kill_child", "--ignored", "--nocapture", "--test-threads=1"], &d, 50, 11);
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    assert_eq!(r.ok, 50);
    assert!(r.last_generation >= 2, "the child must have saved several maps ({r:?})");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn serve_loop_loads_the_site_map_and_saves_it_from_balls_in_lock() {
    use hiball::motion::{generated_path, Room};
    use hiball::server::{EstimateSink, LedStoreSink};
    use hiball::sim::{Lab, LabConfig, RunOptions};
    use std::sync::atomic::AtomicBool;

    let d = scratch("sink");
    let c = Ceiling::unc_default();
    let id = FileIdentity::for_ceiling(&c, Some(1));
    let opts = LedStoreOptions { save_interval_s: 0.5, ..LedStoreOptions::default() };
    // A current map the run must start from: LED 0 marked with many updates.
    let mut start = unc_map(5e-3);
    start.get_mut(0).unwrap().updates = 12_345;
    {
        let mut store = LedStore::open(&d, opts.clone(), id.clone(), c.len()).unwrap();
        assert!(matches!(store.offer(&start, &[]).unwrap(), Offer::Saved { .. }));
    }
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], c.height_m());
    let path = generated_path("walk", 2.0, 5, &room).unwrap();
    let mut lab = Lab::new(c.clone(), vec![path], LabConfig::default()).unwrap();
    let mut sink = LedStoreSink::new(LedStore::open(&d, opts.clone(), id.clone(), c.len()).unwrap());
    let run = RunOptions { duration_s: 2.0, ..RunOptions::default() };
    let stop = AtomicBool::new(false);
    {
        let mut sinks: Vec<&mut dyn EstimateSink> = vec![&mut sink];
        let mut tracker = hiball::sim::start_for_run(&lab, hiball::tracker::TrackerConfig::default(), &run, None).unwrap();
        let session = hiball::sim::session_options(&lab, &run, false);
        hiball::session::run_scored(&mut lab, &mut tracker, &session, &mut sinks, &stop, &serde_json::Value::Null).unwrap();
    }
    let r = sink.report().clone();
    assert!(r.saved >= 2, "{r:?}");
    assert_eq!(r.rejected, 0, "{r:?}");
    let saved = LedDatabase::load(d.join("leds.json"), Some(c.len())).unwrap();
    assert_eq!(saved.identity(), Some(&id));
    assert!(saved.leds()[0].updates >= 12_345, "the run started from the site's map");
    assert!(saved.leds().iter().filter(|l| l.updates > 0).count() > 10, "the run refined the map");
    assert!(!LedStore::open(&d, opts, id, c.len()).unwrap().history().unwrap().is_empty());
    std::fs::remove_dir_all(&d).unwrap();
}
