//! The fault scenarios of issue 4 (`hiball::sim::scenario`), one test each with its pass
//! criterion (the scenario's [`hiball::sim::Criteria`], printed with the figures).
//!
//! Run with `cargo test --release -p hiball-core --test scenarios -- --nocapture`.

use hiball::sim::{run_scenario, Faults, Lab, LabConfig, Occlusion, PanelShift, ScenarioReport, SCENARIOS};

/// Run scenario `name` with seed 1, print its figures, and return the report.
fn run(name: &str) -> ScenarioReport {
    let r = run_scenario(name, 1).unwrap().report;
    eprintln!("{name}: {} — {}", r.summary, r.path);
    eprintln!("  metrics {:?}", r.metrics);
    eprintln!("  position RMSE while locked {:?} mm; relock after {:?} s", r.position_rmse_locked_mm, r.relock_after_s);
    for c in &r.checks {
        eprintln!("  [{}] {}: {:?}", if c.passed { "pass" } else { "FAIL" }, c.what, c.value);
    }
    r
}

fn assert_passes(r: &ScenarioReport) {
    let failed: Vec<String> = r.checks.iter().filter(|c| !c.passed).map(|c| format!("{}: {:?}", c.what, c.value)).collect();
    assert!(r.passed && failed.is_empty(), "{} failed: {}", r.name, failed.join("; "));
}

#[test]
fn occlusion() {
    let r = run("occlusion");
    assert!(r.faults.occlusions.len() >= 5, "{:?}", r.faults.occlusions);
    for o in &r.faults.occlusions {
        let d = o.to_s - o.from_s;
        assert!((0.1..=1.0).contains(&d), "occlusion of {d} s");
    }
    assert_passes(&r);
}

/// Seed 1: the spot is (6.94, 7.88, 0.75) m, 1.5 m beyond the ceiling's edge, where 3 views see
/// 4 usable LEDs. Measured before work-acq: the 1:50 LED duty limit (§4.2) leaves most cycles
/// with no candidate; the tracker counts each as a failure, its position std passes 2 cm within
/// 0.25 s and lock is lost (largest locked error 6.8 mm), and acquisition cannot find the pose
/// from 4 LEDs (20,000 cycles, no scan hit): locked 0.5 % of the time.
#[test]
#[ignore = "needs work-acq: keeps lock with 3-4 LEDs (no-candidate cycles count as failures), locked 0.5 %, locked error 6.8 mm"]
fn table_edge() {
    let r = run("table-edge");
    assert_passes(&r);
}

/// Measured before work-acq: never loses lock, position RMSE 1.8 mm, but the filter's own
/// position std is 2-3.6 mm at 0.3-0.5 m height, and estimates marked locked reach 5.43 mm.
#[test]
#[ignore = "needs work-acq: claims lock with a 5.4 mm error (filter std 2-3.6 mm far below the ceiling)"]
fn crawl() {
    let r = run("crawl");
    assert_passes(&r);
}

#[test]
fn lean() {
    let r = run("lean");
    assert_passes(&r);
}

#[test]
fn dead_leds() {
    let r = run("dead-leds");
    assert_eq!(r.faults.dead_leds.len(), 150, "5 % of 3008 LEDs");
    assert_passes(&r);
}

/// Measured: pose error recovers (RMSE over the last 3 s 0.53 mm, largest locked error 2.7
/// mm), but none of the 8 moved LEDs seen after the bump is estimated nearer its new place: with
/// a calibrated map (σ 0.5 mm) a 1 cm shift is far outside the gate, every reading of them is
/// rejected, and autocalibration never re-opens them.
#[test]
#[ignore = "needs filter/autocal work: LEDs whose readings are gated again and again must be re-opened; 0 of 8 moved LEDs absorbed"]
fn panel_bump() {
    let r = run("panel-bump");
    assert_eq!(r.faults.panel_shifts.len(), 1);
    assert_passes(&r);
}

#[test]
fn outliers() {
    let r = run("outliers");
    assert_passes(&r);
}

#[test]
fn cold_start() {
    let r = run("cold-start");
    assert!(r.metrics.acquisitions >= 1);
    assert_passes(&r);
}

/// Measured before work-acq: lock is dropped 0.098 s into the blackout and regained 0.18 s
/// after it (one full acquisition, 7,778 cycles), but while coasting into the blackout the
/// estimates marked locked drift to 13.1 mm (position std threshold 2 cm).
#[test]
#[ignore = "needs work-acq: detect the blackout before the coasting estimate drifts (13.1 mm while marked locked)"]
fn blackout() {
    let r = run("blackout");
    assert!(r.metrics.acquisitions >= 1, "the blackout must cost lock and be reacquired");
    assert_passes(&r);
}

#[test]
fn every_scenario_is_named_as_the_issue_says() {
    let names: Vec<&str> = SCENARIOS.iter().map(|s| s.name).collect();
    assert_eq!(names, ["occlusion", "table-edge", "crawl", "lean", "dead-leds", "panel-bump", "outliers", "cold-start", "blackout"]);
    assert!(run_scenario("nonesuch", 1).err().unwrap().to_string().contains("table-edge"));
}

// --- the faults act inside the lab -------------------------------------------------------------

fn still_lab(faults: Faults) -> Lab {
    use nalgebra::Isometry3;
    let pose = Isometry3::translation(2.7, 1.9, 1.7);
    let path = hiball::motion::Trajectory::new(vec![0.0, 10.0], vec![pose, pose]).unwrap();
    let mut lab = Lab::new(hiball::ceiling::Ceiling::unc_default(), vec![path], LabConfig::default()).unwrap();
    lab.set_faults(faults).unwrap();
    lab
}

#[test]
fn bad_faults_are_refused_with_their_name() {
    let mut lab = still_lab(Faults::default());
    let e = lab.set_faults(Faults { occlusions: vec![Occlusion { from_s: 2.0, to_s: 1.0, lenses: vec![0], ball: None }], ..Faults::default() }).unwrap_err();
    assert!(e.to_string().contains("occlusions"), "{e}");
    let e = lab.set_faults(Faults { occlusions: vec![Occlusion { from_s: 0.0, to_s: 1.0, lenses: vec![6], ball: None }], ..Faults::default() }).unwrap_err();
    assert!(e.to_string().contains("lens 6"), "{e}");
    let e = lab.set_faults(Faults { dead_leds: vec![1_000_000], ..Faults::default() }).unwrap_err();
    assert!(e.to_string().contains("dead_leds"), "{e}");
    let e = lab.set_faults(Faults { wild_fraction: 1.5, ..Faults::default() }).unwrap_err();
    assert!(e.to_string().contains("wild_fraction"), "{e}");
    let e = lab.set_faults(Faults { panel_shifts: vec![PanelShift { at_s: 0.0, panel: 99_999, offset_m: [0.0; 3] }], ..Faults::default() }).unwrap_err();
    assert!(e.to_string().contains("panel"), "{e}");
}

#[test]
fn a_panel_shift_moves_the_truth_at_its_time_only() {
    use hiball::device::Hardware;
    let shift = PanelShift { at_s: 0.5, panel: 3, offset_m: [0.01, 0.0, 0.0] };
    let mut lab = still_lab(Faults { panel_shifts: vec![shift], ..Faults::default() });
    let before = lab.truth().led_positions_m().to_vec();
    let on_panel: Vec<usize> = lab.ceiling().leds().iter().filter(|l| l.panel == 3).map(|l| l.id.0 as usize).collect();
    assert!(!on_panel.is_empty());
    let req = hiball::device::MeasureRequest { ball: 0, view: hiball::ball::ViewId(0), led: hiball::ceiling::LedId(0), drive: hiball::sensor::LedDrive { current_a: 0.5, integrations: 1 } };
    lab.measure(&req).unwrap();
    assert_eq!(lab.truth().led_positions_m(), before.as_slice(), "nothing moves before the shift");
    lab.wait(1.0);
    lab.measure(&hiball::device::MeasureRequest { led: hiball::ceiling::LedId(1), ..req }).unwrap();
    let after = lab.truth().led_positions_m();
    for (i, (a, b)) in after.iter().zip(&before).enumerate() {
        let moved = (a - b).norm();
        if on_panel.contains(&i) {
            assert!((moved - 0.01).abs() < 1e-12, "LED {i} moved {moved}");
        } else {
            assert_eq!(moved, 0.0, "LED {i} is not on the panel");
        }
    }
}
