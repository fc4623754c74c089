//! Tests of the ceiling: layouts, geometry, addressing, pulse limits, spatial index, emitter.

use super::*;
use crate::Error;
use proptest::prelude::*;

fn data(name: &str) -> String {
    format!("{}/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn parse_err(src: &str) -> (String, usize, String) {
    match Ceiling::from_toml_str(src, "bad.toml") {
        Err(Error::Parse { file, line, msg }) => (file, line, msg),
        Err(other) => panic!("expected a parse error, got {other}"),
        Ok(c) => panic!("expected a parse error, got a ceiling of {} LEDs", c.len()),
    }
}

// ----------------------------------------------------------------------------- the UNC lab

#[test]
fn unc_lab_figures() {
    let c = Ceiling::unc_default();
    assert_eq!(c.panels().len(), 94);
    assert_eq!(c.len(), 94 * 32);
    assert_eq!(c.height_m(), 2.95);
    assert!(c.leds().iter().all(|l| l.position_m.z == 2.95));
    assert!(c
        .leds()
        .iter()
        .all(|l| l.normal.into_inner() == -Vector3::z()));
    // LED extent: 9 × 14 cells of 0.61 m, minus the pattern's margins in its cell:
    // 30.5 − 3.5 × 7.6 = 3.9 cm along the strips (x), 30.5 − 1.5 × 15.2 = 7.7 cm across (y).
    let (lo, hi) = c.bounds_xy();
    assert!(
        (lo[0] - 0.039).abs() < 1e-9 && (lo[1] - 0.077).abs() < 1e-9,
        "{lo:?}"
    );
    assert!(
        (hi[0] - (9.0 * 0.61 - 0.039)).abs() < 1e-9 && (hi[1] - (14.0 * 0.61 - 0.077)).abs() < 1e-9,
        "{hi:?}"
    );
    // About 5.5 m × 8.5 m.
    assert!((5.4..5.6).contains(&(9.0 * 0.61)) && (8.4..8.6).contains(&(14.0 * 0.61)));
}

#[test]
fn unc_lab_is_l_shaped() {
    let c = Ceiling::unc_default();
    let mut v = Vec::new();
    // The storage room: x > 3.05 m, y > 3.66 m holds no LED ...
    c.leds_in_box([3.06, 3.67], [10.0, 10.0], &mut v);
    assert!(v.is_empty(), "{} LEDs in the storage room", v.len());
    // ... while the other three corners of the bounding box are populated.
    for (lo, hi) in [
        ([0.0, 0.0], [0.6, 0.6]),
        ([4.9, 0.0], [5.5, 0.6]),
        ([0.0, 7.9], [0.6, 8.6]),
    ] {
        c.leds_in_box(lo, hi, &mut v);
        assert_eq!(v.len(), 32, "corner {lo:?}");
    }
    // The L's area: 94 cells of 0.61².
    let area = c.panels().len() as f64 * 0.61 * 0.61;
    assert!((area - 34.98).abs() < 0.01, "{area}");
}

#[test]
fn panel_geometry_matches_the_paper() {
    let c = Ceiling::rectangle(2, 2, 3.0).unwrap();
    for panel in c.panels() {
        let led = |k: u32| c.led(LedId(panel.first_led.0 + k)).position_m;
        // Along a strip (strips along x): 7.6 cm period.
        for s in 0..4 {
            for i in 0..7 {
                let d = led(8 * s + i + 1) - led(8 * s + i);
                assert!((d.x - 0.076).abs() < 1e-12 && d.y.abs() < 1e-12);
            }
        }
        // Between strips: 15.2 cm.
        for s in 0..3 {
            let d = led(8 * (s + 1)) - led(8 * s);
            assert!((d.y - 0.152).abs() < 1e-12 && d.x.abs() < 1e-12);
        }
        // Centred in its 61 cm cell.
        let mean = (0..32).fold(Vector3::zeros(), |a, k| a + led(k).coords) / 32.0;
        assert!((mean - panel.centre_m.coords).norm() < 1e-12);
        let cell = (
            (panel.centre_m.x / 0.61).floor(),
            (panel.centre_m.y / 0.61).floor(),
        );
        assert!((panel.centre_m.x - (cell.0 + 0.5) * 0.61).abs() < 1e-12);
        assert!((panel.centre_m.y - (cell.1 + 0.5) * 0.61).abs() < 1e-12);
    }
    // The lattice continues across a panel join with a 2 mm step: 8 × 7.6 = 60.8 cm.
    let a = c
        .panels()
        .iter()
        .find(|p| p.centre_m.x < 0.61 && p.centre_m.y < 0.61)
        .unwrap();
    let b = c
        .panels()
        .iter()
        .find(|p| p.centre_m.x > 0.61 && p.centre_m.y < 0.61)
        .unwrap();
    let gap =
        c.led(LedId(b.first_led.0)).position_m.x - c.led(LedId(a.first_led.0 + 7)).position_m.x;
    assert!((gap - 0.078).abs() < 1e-12, "{gap}");
    assert!((8.0 * 0.076_f64 - 0.608).abs() < 1e-12 && (4.0 * 0.152_f64 - 0.608).abs() < 1e-12);
}

#[test]
fn strips_along_y_rotates_the_panel() {
    let c = Ceiling::from_toml_str(
        "height_m = 3\n[[panel]]\ncentre_m = [1.0, 1.0]\nstrips_along = \"y\"\n",
        "t",
    )
    .unwrap();
    let d = c.led(LedId(1)).position_m - c.led(LedId(0)).position_m;
    assert!((d.y - 0.076).abs() < 1e-12 && d.x.abs() < 1e-12);
    let d = c.led(LedId(8)).position_m - c.led(LedId(0)).position_m;
    assert!((d.x - 0.152).abs() < 1e-12 && d.y.abs() < 1e-12);
}

#[test]
fn neighbouring_panels_are_on_different_ports() {
    for c in [
        Ceiling::unc_default(),
        Ceiling::from_file(data("checkerboard.toml")).unwrap(),
    ] {
        let mut pairs = 0;
        for a in c.panels() {
            for b in c.panels() {
                let d = a.centre_m - b.centre_m;
                // Side-by-side and diagonal neighbours.
                if a.index < b.index && d.x.abs() < 0.62 && d.y.abs() < 0.62 {
                    assert_ne!(a.port, b.port, "panels {} and {}", a.index, b.index);
                    pairs += 1;
                }
            }
        }
        assert!(pairs > 10);
        for p in 0..4 {
            assert!(!c.chain(p).is_empty());
        }
    }
}

#[test]
fn led_ids_follow_the_documented_order() {
    let c = Ceiling::unc_default();
    for (i, led) in c.leds().iter().enumerate() {
        assert_eq!(led.id, LedId(i as u32));
        let panel = &c.panels()[led.panel as usize];
        assert_eq!(led.id.0, panel.first_led.0 + u32::from(led.address.led));
        assert_eq!(panel.first_led.0, 32 * panel.index);
    }
    // Serpentine rows: panel 0 at cell (0,0), panel 8 at (8,0), panel 9 at (8,1).
    let cell = |p: usize| {
        let c0 = c.panels()[p].centre_m;
        ((c0.x / 0.61).floor() as i32, (c0.y / 0.61).floor() as i32)
    };
    assert_eq!(cell(0), (0, 0));
    assert_eq!(cell(8), (8, 0));
    assert_eq!(cell(9), (8, 1));
}

// ----------------------------------------------------------------------------- addressing

fn all_layouts() -> Vec<Ceiling> {
    let mut v = vec![
        Ceiling::unc_default(),
        Ceiling::rectangle(3, 5, 2.8).unwrap(),
    ];
    for f in [
        "rectangle.toml",
        "checkerboard.toml",
        "strips.toml",
        "example_layout.toml",
        "unc_lab.toml",
    ] {
        v.push(Ceiling::from_file(data(f)).unwrap());
    }
    v
}

#[test]
fn every_led_round_trips_through_the_daisy_chain() {
    for c in all_layouts() {
        for led in c.leds() {
            assert_eq!(c.address_of(led.id), led.address);
            assert_eq!(
                c.led_at(led.address).unwrap(),
                led.id,
                "{}: {}",
                c.name(),
                led.address
            );
        }
        // And every address that exists reaches the LED that carries it.
        let mut count = 0;
        for port in 0..4u8 {
            let chain = c.chain(port);
            for code in 0..chain.len() as u16 {
                for l in 0..32u8 {
                    match c.led_at(LedAddress {
                        port,
                        panel_code: code,
                        led: l,
                    }) {
                        Ok(id) => {
                            assert_eq!(
                                c.led(id).address,
                                LedAddress {
                                    port,
                                    panel_code: code,
                                    led: l
                                }
                            );
                            count += 1;
                        }
                        Err(Error::Invalid { msg, .. }) => {
                            assert!(msg.contains("has no LED"), "{msg}")
                        }
                        Err(e) => panic!("{e}"),
                    }
                }
            }
        }
        assert_eq!(count, c.len(), "{}", c.name());
    }
}

#[test]
fn the_chain_rule_is_positional() {
    let c = Ceiling::unc_default();
    for port in 0..4u8 {
        for (pos, &p) in c.chain(port).panels().iter().enumerate() {
            let panel = &c.panels()[p as usize];
            assert_eq!((panel.port, panel.code as usize), (port, pos));
        }
    }
    let p = &c.panels()[0];
    assert_eq!(p.receive(0), ChainStep::Execute);
    assert_eq!(p.receive(5), ChainStep::PassOn(4));
}

#[test]
fn addresses_past_the_chain_are_clear_errors() {
    let c = Ceiling::unc_default();
    let n = c.chain(1).len() as u16;
    let e = c
        .led_at(LedAddress {
            port: 1,
            panel_code: n,
            led: 0,
        })
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("runs past the end") && e.contains(&format!("{n} panels")),
        "{e}"
    );
    let e = c
        .led_at(LedAddress {
            port: 4,
            panel_code: 0,
            led: 0,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("port 4 does not exist"), "{e}");
    let e = c
        .led_at(LedAddress {
            port: 0,
            panel_code: 0,
            led: 32,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("has no LED 32"), "{e}");
    assert!(c
        .led_at(LedAddress {
            port: 1,
            panel_code: n - 1,
            led: 31
        })
        .is_ok());
}

// ----------------------------------------------------------------------------- layout files

#[test]
fn example_layouts_parse_with_expected_figures() {
    let r = Ceiling::from_file(data("rectangle.toml")).unwrap();
    assert_eq!((r.panels().len(), r.len()), (48, 1536));
    let k = Ceiling::from_file(data("checkerboard.toml")).unwrap();
    assert_eq!((k.panels().len(), k.len()), (32, 1024));
    let s = Ceiling::from_file(data("strips.toml")).unwrap();
    assert_eq!((s.panels().len(), s.len()), (24, 720));
    assert!(s
        .panels()
        .iter()
        .all(|p| matches!(p.kind, PanelKind::StripSegment { .. })));
    assert_eq!(s.panels()[1].led_count, 28);
    // Controllers round-robin over the ports: 6 per port.
    for p in 0..4 {
        assert_eq!(s.chain(p).len(), 6);
    }
    let e = Ceiling::from_file(data("example_layout.toml")).unwrap();
    // Grid 4×3 minus [0,2] minus the 2×2 block = 7; checkerboard 4×4 phase 1 = 8; 1 panel;
    // a 40-LED strip in 2 controllers of 20; a 30-LED wall strip in 1 controller.
    assert_eq!(e.panels().len(), 7 + 8 + 1 + 2 + 1);
    assert_eq!(e.len(), 16 * 32 + 40 + 30);
    let wall: Vec<_> = e.leds().iter().filter(|l| l.normal.x == 1.0).collect();
    assert_eq!(wall.len(), 30);
    assert!(wall
        .iter()
        .all(|l| l.position_m.z == 2.0 && l.position_m.x == -0.05));
    assert_eq!(e.name(), "example");
    assert_eq!(s.name(), "3rdTech-style strips");
    // The single panel is on port 3 as asked.
    assert!(e.panels().iter().any(|p| matches!(
        p.kind,
        PanelKind::Panel {
            strips_along: Axis::Y
        }
    ) && p.port == 3));
}

#[test]
fn embedded_lab_is_the_data_file() {
    let a = Ceiling::unc_default();
    let b = Ceiling::from_file(data("unc_lab.toml")).unwrap();
    assert_eq!(a.leds(), b.leds());
    assert_eq!(a.panels().len(), b.panels().len());
}

#[test]
fn file_order_sets_chain_order() {
    let src = "height_m = 3\n[[panel]]\ncentre_m = [5.0, 5.0]\nport = 0\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 2\nrows = 1\nport = 0\nchain = \"rows\"\n[[panel]]\ncentre_m = [9.0, 9.0]\nport = 0\n";
    let c = Ceiling::from_toml_str(src, "t").unwrap();
    let xs: Vec<f64> = c
        .chain(0)
        .panels()
        .iter()
        .map(|&p| c.panels()[p as usize].centre_m.x)
        .collect();
    let want = [5.0, 0.305, 0.915, 9.0];
    assert!(
        xs.len() == 4 && xs.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
        "{xs:?}"
    );
    assert_eq!(c.panels()[3].line, 11);
}

#[test]
fn malformed_layouts_name_file_line_and_problem() {
    let cases: &[(&str, usize, &str)] = &[
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolums = 3\nrows = 2\n", 4, "unknown field `colums`"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = -3\nrows = 2\n", 4, "`columns` must be in 1..="),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\nport = 4\n", 6, "`port` 4 is out of range"),
        ("height_m = nan\n[[panel]]\ncentre_m = [0, 0]\n", 1, "`height_m` must be a finite number"),
        ("height_m = -2.5\n[[panel]]\ncentre_m = [0, 0]\n", 1, "`height_m` must be > 0"),
        ("height_m = 3\n\n[[panel]]\ncentre_m = [0, nan]\n", 4, "`centre_m` must hold finite numbers"),
        ("height_m = 3\n[[panel]]\ncentre_m = [0, 0, 1]\n", 3, "`centre_m` must have 2 numbers"),
        ("[[panel]]\ncentre_m = [0, 0]\n", 1, "missing field `height_m`"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\nrows = 2\n", 2, "missing field `columns`"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 2.5\nrows = 2\n", 4, "expected i64"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\nomit = [[3, 0]]\n", 6, "outside the 3 × 2 grid"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\nchain = \"spiral\"\n", 6, "unknown `chain` order \"spiral\""),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\ncell_m = 0.5\n", 6, "smaller than a panel"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\nphase = 1\n", 6, "unknown key `phase`"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\nstrips_along = \"z\"\n", 6, "`strips_along` must be"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 3\nrows = 2\nomit_blocks = [{ column = 1, row = 0, columns = 3, rows = 1 }]\n", 6, "omit_blocks.columns"),
        ("height_m = 3\n", 1, "no elements"),
        ("height_m = 3\nheight_m = 4\n", 2, "duplicate key"),
        ("height_m = 3\n[[panel]\ncentre_m = [0, 0]\n", 2, ""),
        ("height_m = 3\nversion = 2\n[[panel]]\ncentre_m = [0, 0]\n", 2, "`version` must be in 1..=1"),
        ("height_m = 3\n[[strip]]\nstart_m = [0, 0]\ndirection = [0, 0]\ncount = 3\nspacing_m = 0.1\n", 4, "non-zero direction"),
        ("height_m = 3\n[[strip]]\nstart_m = [0, 0]\ndirection = [1, 0]\ncount = 0\nspacing_m = 0.1\n", 5, "`count` must be in 1..="),
        ("height_m = 3\n[[strip]]\nstart_m = [0, 0]\ndirection = [1, 0]\ncount = 3\nspacing_m = -0.1\n", 6, "`spacing_m` must be > 0"),
        ("height_m = 3\n[[strip]]\nstart_m = [0, 0]\ndirection = [1, 0]\ncount = 3\nspacing_m = 0.1\nleds_per_controller = 33\n", 7, "leds_per_controller"),
        // Overlaps: reported at the later element.
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 2\nrows = 2\n\n[[panel]]\ncentre_m = [0.305, 0.305]\n", 7, "overlapping LEDs: [[panel_grid]] at line 2 and [[panel]] at line 7"),
        ("height_m = 3\n[[strip]]\nstart_m = [0, 0]\ndirection = [1, 0]\ncount = 10\nspacing_m = 0.002\n", 2, "2.0 mm apart"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 1\nrows = 1\nomit = [[0, 0]]\n", 0, "no LEDs"),
    ];
    for (src, line, what) in cases {
        let (file, got_line, msg) = parse_err(src);
        assert_eq!(file, "bad.toml");
        assert_eq!(got_line, *line, "line for {src:?}: {msg}");
        assert!(msg.contains(what), "message for {src:?}: {msg}");
        let full = Ceiling::from_toml_str(src, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(full.starts_with(&format!("bad.toml:{line}: ")), "{full}");
    }
}

#[test]
fn missing_file_is_an_io_error() {
    match Ceiling::from_file("/nonexistent/ceiling.toml") {
        Err(Error::Io { path, .. }) => assert!(path.contains("ceiling.toml")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn programmatic_constructors() {
    let r = Ceiling::rectangle(3, 2, 2.5).unwrap();
    assert_eq!((r.len(), r.height_m()), (192, 2.5));
    assert!(Ceiling::rectangle(0, 2, 2.5).is_err());
    assert!(Ceiling::rectangle(2, 2, f64::NAN).is_err());
    assert!(Ceiling::rectangle(2, 2, -1.0).is_err());
    let s = Ceiling::synthetic_grid(1_000_000, 3.0).unwrap();
    assert!(s.len() >= 1_000_000 && s.len() < 1_010_000, "{}", s.len());
    assert!(s.chain(0).len() < 65_536);
    for id in [0u32, 123_456, s.len() as u32 - 1] {
        assert_eq!(s.led_at(s.address_of(LedId(id))).unwrap(), LedId(id));
    }
}

// ----------------------------------------------------------------------------- spatial index

fn brute_force(c: &Ceiling, lo: [f64; 2], hi: [f64; 2]) -> Vec<LedId> {
    let mut v: Vec<LedId> = c
        .leds()
        .iter()
        .filter(|l| {
            l.position_m.x >= lo[0]
                && l.position_m.x <= hi[0]
                && l.position_m.y >= lo[1]
                && l.position_m.y <= hi[1]
        })
        .map(|l| l.id)
        .collect();
    v.sort();
    v
}

fn indexed(c: &Ceiling, lo: [f64; 2], hi: [f64; 2]) -> Vec<LedId> {
    let mut v = Vec::new();
    c.leds_in_box(lo, hi, &mut v);
    let n = v.len();
    v.sort();
    v.dedup();
    assert_eq!(n, v.len(), "duplicates in the query result");
    v
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn index_matches_brute_force(
        which in 0usize..3,
        cx in -1.0f64..10.0, cy in -1.0f64..10.0,
        w in 0.0f64..3.0, h in 0.0f64..3.0,
    ) {
        let layouts = LAYOUTS.with(|l| l.clone());
        let c = &layouts[which];
        let lo = [cx - w / 2.0, cy - h / 2.0];
        let hi = [cx + w / 2.0, cy + h / 2.0];
        prop_assert_eq!(indexed(c, lo, hi), brute_force(c, lo, hi));
    }

    #[test]
    fn index_exact_on_led_coordinates(which in 0usize..3, i in any::<prop::sample::Index>(), j in any::<prop::sample::Index>()) {
        // Boxes whose edges pass exactly through LED coordinates (closed-box boundary cases).
        let layouts = LAYOUTS.with(|l| l.clone());
        let c = &layouts[which];
        let a = c.leds()[i.index(c.len())].position_m;
        let b = c.leds()[j.index(c.len())].position_m;
        let lo = [a.x.min(b.x), a.y.min(b.y)];
        let hi = [a.x.max(b.x), a.y.max(b.y)];
        prop_assert_eq!(indexed(c, lo, hi), brute_force(c, lo, hi));
    }

    #[test]
    fn index_on_random_3d_points(pts in prop::collection::vec((-5.0f64..5.0, -5.0f64..5.0, 0.0f64..3.0), 1..200),
                                 lo in (-6.0f64..6.0, -6.0f64..6.0), size in (0.0f64..4.0, 0.0f64..4.0)) {
        // LEDs off the ceiling plane (wall strips): one single-LED strip per point, at its own z.
        let mut src = String::from("height_m = 3\n");
        for (x, y, z) in &pts {
            src += &format!("[[strip]]\nstart_m = [{x:?}, {y:?}, {z:?}]\ndirection = [1, 0]\ncount = 1\nspacing_m = 1\n");
        }
        match Ceiling::from_toml_str(&src, "pts") {
            Ok(c) => {
                let lo = [lo.0, lo.1];
                let hi = [lo[0] + size.0, lo[1] + size.1];
                prop_assert_eq!(indexed(&c, lo, hi), brute_force(&c, lo, hi));
            }
            Err(e) => prop_assert!(e.to_string().contains("overlapping"), "{}", e),
        }
    }
}

thread_local! {
    static LAYOUTS: Vec<Ceiling> = vec![
        Ceiling::unc_default(),
        Ceiling::from_file(data("example_layout.toml")).unwrap(),
        Ceiling::from_file(data("strips.toml")).unwrap(),
    ];
}

#[test]
fn index_degenerate_boxes() {
    let c = Ceiling::unc_default();
    let mut v = vec![LedId(7)];
    c.leds_in_box([f64::NAN, 0.0], [1.0, 1.0], &mut v);
    assert!(v.is_empty());
    c.leds_in_box([1.0, 1.0], [0.0, 2.0], &mut v);
    assert!(v.is_empty());
    c.leds_in_box([f64::NEG_INFINITY; 2], [f64::INFINITY; 2], &mut v);
    assert_eq!(v.len(), c.len());
    c.leds_in_box([100.0, 100.0], [200.0, 200.0], &mut v);
    assert!(v.is_empty());
    c.leds_in_box([-200.0, -200.0], [-100.0, -100.0], &mut v);
    assert!(v.is_empty());
    let led = c.led(LedId(1234)).position_m;
    c.leds_in_box([led.x, led.y], [led.x, led.y], &mut v);
    assert_eq!(v, vec![LedId(1234)]);
    let mut n = 0;
    c.for_each_led_in_box([0.0, 0.0], [0.61, 0.61], |_| n += 1);
    assert_eq!(n, 32);
}

#[test]
fn index_on_a_million_leds() {
    let c = Ceiling::synthetic_grid(1_000_000, 3.0).unwrap();
    let (lo, hi) = c.bounds_xy();
    let mut v = Vec::new();
    for k in 0..20 {
        let t = k as f64 / 20.0;
        let cx = lo[0] + t * (hi[0] - lo[0]);
        let cy = hi[1] - t * (hi[1] - lo[1]);
        let (a, b) = ([cx - 0.15, cy - 0.15], [cx + 0.15, cy + 0.15]);
        c.leds_in_box(a, b, &mut v);
        v.sort();
        assert_eq!(v, brute_force(&c, a, b));
    }
    assert!(
        c.index_cell_m() > 0.1 && c.index_cell_m() < 0.5,
        "{}",
        c.index_cell_m()
    );
}

// ----------------------------------------------------------------------------- pulse guard

#[test]
fn guard_enforces_each_limit() {
    let c = Ceiling::rectangle(2, 2, 3.0).unwrap();
    let mut g = PulseGuard::new(&c);
    let led = LedId(0);
    let limit = |r: crate::Result<()>| matches!(r, Err(Error::Limit(_)));
    let invalid = |r: crate::Result<()>| matches!(r, Err(Error::Invalid { .. }));
    assert!(limit(g.check(led, 2.01, 100e-6, 0.0)));
    assert!(limit(g.check(led, 0.0, 100e-6, 0.0)));
    assert!(g.check(led, 2.0, 200e-6, 0.0).is_ok());
    assert!(limit(g.check(led, 1.0, 200.1e-6, 0.0)));
    assert!(limit(g.check(led, 1.0, 0.5e-6, 0.0)));
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        assert!(invalid(g.check(led, bad, 100e-6, 0.0)));
        assert!(invalid(g.check(led, 1.0, bad, 0.0)));
        assert!(invalid(g.check(led, 1.0, 100e-6, bad)));
    }
    assert!(invalid(g.check(LedId(128), 1.0, 100e-6, 0.0)));
    assert!(limit(g.check(led, 1.0, 100e-6, 2e7)));

    // Duty cycle: after a 100 µs flash, 5 ms dark before the next of that LED.
    g.record(led, 2.0, 100e-6, 1.0).unwrap();
    let e = g
        .check(led, 1.0, 100e-6, 1.0 + 100e-6 + 4.9e-3)
        .unwrap_err()
        .to_string();
    assert!(e.contains("duty cycle"), "{e}");
    assert!(g.check(led, 1.0, 100e-6, 1.0 + 100e-6 + 5.0e-3).is_ok());
    // ... and 50 × the *longer* pulse: a 200 µs pulse next needs 10 ms.
    assert!(limit(g.check(led, 1.0, 200e-6, 1.0 + 100e-6 + 9.9e-3)));
    assert!(g
        .check(led, 1.0, 200e-6, g.earliest_start_s(led, 200e-6))
        .is_ok());

    // One LED at a time per port; other ports are free.
    let same_port = c
        .leds()
        .iter()
        .find(|l| l.id != led && l.address.port == c.port_of(led))
        .unwrap()
        .id;
    let other_port = c
        .leds()
        .iter()
        .find(|l| l.address.port != c.port_of(led))
        .unwrap()
        .id;
    let e = g
        .check(same_port, 1.0, 10e-6, 1.00005)
        .unwrap_err()
        .to_string();
    assert!(e.contains("busy"), "{e}");
    assert!(g.check(same_port, 1.0, 10e-6, 1.0001).is_ok());
    assert!(g.check(other_port, 1.0, 10e-6, 1.00005).is_ok());
    // Out of order on a port: refused.
    assert!(limit(g.check(same_port, 1.0, 10e-6, 0.5)));
    // Rejected requests change nothing.
    assert!(g.record(same_port, 3.0, 10e-6, 2.0).is_err());
    assert_eq!(g.port_busy_until_s(c.port_of(led)), 1.0 + 100e-6);
    assert!(g.earliest_start_s(LedId(9999), 1e-4).is_nan());
    assert!(g.earliest_start_s(led, f64::NAN).is_nan());
}

#[test]
fn guard_limits_validate() {
    let c = Ceiling::rectangle(1, 1, 3.0).unwrap();
    let bad = PulseLimits {
        max_current_a: f64::NAN,
        ..PulseLimits::default()
    };
    assert!(PulseGuard::with_limits(&c, bad).is_err());
    let bad = PulseLimits {
        min_on_time_s: 1e-3,
        ..PulseLimits::default()
    };
    assert!(PulseGuard::with_limits(&c, bad).is_err());
    assert!(PulseGuard::with_limits(&c, PulseLimits::default()).is_ok());
}

/// One request in a hostile sequence.
#[derive(Debug, Clone)]
struct Req {
    led: u32,
    current_a: f64,
    on_time_s: f64,
    /// `Ok(delta)`: start at the guard's earliest start + delta (probing the boundary);
    /// `Err(t)`: start at the absolute time t.
    start: std::result::Result<f64, f64>,
}

fn hostile_f64(good: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => good,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => -1.0f64..0.0,
        1 => Just(0.0),
        1 => 0.0f64..10.0,
    ]
}

fn req() -> impl Strategy<Value = Req> {
    (
        0u32..10,
        prop_oneof![8 => 0.001f64..2.0, 1 => Just(2.0), 2 => hostile_f64(2.0..3.0)],
        prop_oneof![6 => 1e-6f64..200e-6, 1 => Just(200e-6), 1 => Just(1e-6), 2 => hostile_f64(200e-6..1e-3)],
        prop_oneof![
            6 => (-1e-4f64..1e-3).prop_map(Ok),
            1 => Just(Ok(0.0)),
            1 => Just(Ok(-1e-12)),
            2 => hostile_f64(0.0..0.5).prop_map(Err),
            1 => Just(Err(1e12)),
        ],
    )
        .prop_map(|(led, current_a, on_time_s, start)| Req { led, current_a, on_time_s, start })
}

/// An independent check of an accepted history against every limit (module doc of `guard`).
fn violations(c: &Ceiling, accepted: &[(u32, f64, f64, f64)]) -> Vec<String> {
    let mut bad = Vec::new();
    for &(led, i, t, s) in accepted {
        if !(i > 0.0 && i <= 2.0) {
            bad.push(format!("current {i}"));
        }
        if !(1e-6..=200e-6).contains(&t) {
            bad.push(format!("on-time {t}"));
        }
        if !(s.is_finite() && s >= 0.0) {
            bad.push(format!("start {s}"));
        }
        if led as usize >= c.len() {
            bad.push(format!("led {led}"));
        }
    }
    let mut by_led: std::collections::BTreeMap<u32, Vec<(f64, f64)>> = Default::default();
    let mut by_port: std::collections::BTreeMap<u8, Vec<(f64, f64)>> = Default::default();
    for &(led, _, t, s) in accepted {
        by_led.entry(led).or_default().push((s, t));
        by_port
            .entry(c.port_of(LedId(led)))
            .or_default()
            .push((s, t));
    }
    for (led, mut f) in by_led {
        f.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in f.windows(2) {
            let ((s1, t1), (s2, t2)) = (w[0], w[1]);
            if s2 < (s1 + t1) + 50.0 * t1.max(t2) {
                bad.push(format!(
                    "LED {led}: flash at {s2} only {} after one at {s1}+{t1}",
                    s2 - s1 - t1
                ));
            }
        }
        // The windowed duty cycle implied by the pairwise rule.
        for i in 0..f.len() {
            let mut on = 0.0;
            for j in i..f.len() {
                on += f[j].1;
                let window = f[j].0 + f[j].1 - f[i].0;
                if on > (window + 25.0 * (f[i].1 + f[j].1)) / 51.0 * (1.0 + 1e-9) {
                    bad.push(format!("LED {led}: {on} s on in a {window} s window"));
                }
            }
        }
    }
    for (port, mut f) in by_port {
        f.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in f.windows(2) {
            if w[1].0 < w[0].0 + w[0].1 {
                bad.push(format!(
                    "port {port}: flashes at {} and {} overlap",
                    w[0].0, w[1].0
                ));
            }
        }
    }
    bad
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn guard_never_accepts_a_violation(reqs in prop::collection::vec(req(), 1..120)) {
        // 10 LEDs: LEDs 0..8 share panel 0 (one port); 8 and 9 are on other panels/ports.
        let c = Ceiling::rectangle(2, 2, 3.0).unwrap();
        let leds: Vec<u32> = (0..8).chain([32, 64]).collect();
        let mut g = PulseGuard::new(&c);
        let mut accepted = Vec::new();
        for r in &reqs {
            let led = LedId(leds[r.led as usize]);
            let start = match r.start {
                Ok(delta) => g.earliest_start_s(led, r.on_time_s) + delta,
                Err(t) => t,
            };
            let before = g.clone();
            let checked = g.check(led, r.current_a, r.on_time_s, start);
            let recorded = g.record(led, r.current_a, r.on_time_s, start);
            prop_assert_eq!(checked.is_ok(), recorded.is_ok());
            match recorded {
                Ok(()) => accepted.push((led.0, r.current_a, r.on_time_s, start)),
                Err(Error::Limit(_)) | Err(Error::Invalid { .. }) => {
                    // A refused request leaves the guard unchanged.
                    prop_assert_eq!(format!("{:?}", before), format!("{:?}", g));
                }
                Err(e) => prop_assert!(false, "unexpected error {}", e),
            }
            // Liveness: the earliest start the guard reports is accepted for a valid pulse.
            if r.on_time_s.is_finite() && (1e-6..=200e-6).contains(&r.on_time_s) {
                let t = g.earliest_start_s(led, r.on_time_s);
                if t <= 1e7 {
                    prop_assert!(g.check(led, 1.0, r.on_time_s, t).is_ok());
                }
            }
        }
        let v = violations(&c, &accepted);
        prop_assert!(v.is_empty(), "{:?}", v);
    }
}

#[test]
fn checker_catches_violations() {
    // The independent checker must be able to fail.
    let c = Ceiling::rectangle(2, 2, 3.0).unwrap();
    assert!(!violations(&c, &[(0, 1.0, 1e-4, 0.0), (0, 1.0, 1e-4, 0.004)]).is_empty());
    assert!(!violations(&c, &[(0, 1.0, 1e-4, 0.0), (1, 1.0, 1e-4, 0.00005)]).is_empty());
    assert!(!violations(&c, &[(0, 2.5, 1e-4, 0.0)]).is_empty());
    assert!(violations(
        &c,
        &[
            (0, 1.0, 1e-4, 0.0),
            (32, 1.0, 1e-4, 0.00005),
            (0, 1.0, 1e-4, 0.0051)
        ]
    )
    .is_empty());
}

// ----------------------------------------------------------------------------- emitter

#[test]
fn emitter_pattern_and_current() {
    let m = EmitterModel::SFH_487P;
    let i0 = radiant_intensity_w_per_sr(1.0, 0.0);
    assert!((i0 - 0.06).abs() < 1e-15);
    let half = radiant_intensity_w_per_sr(1.0, 65f64.to_radians());
    assert!((half / i0 - 0.5).abs() < 1e-12);
    assert!(
        (radiant_intensity_w_per_sr(2.0, 0.3) - 2.0 * radiant_intensity_w_per_sr(1.0, 0.3)).abs()
            < 1e-15
    );
    assert_eq!(radiant_intensity_w_per_sr(1.0, 1.6), 0.0);
    assert_eq!(radiant_intensity_w_per_sr(-1.0, 0.1), 0.0);
    assert!(radiant_intensity_w_per_sr(f64::NAN, 0.1).is_nan());
    assert_eq!(
        radiant_intensity_w_per_sr(1.0, -0.4),
        radiant_intensity_w_per_sr(1.0, 0.4)
    );
    // Monotone decreasing with angle.
    let mut last = f64::INFINITY;
    for k in 0..90 {
        let v = radiant_intensity_w_per_sr(1.0, (k as f64).to_radians());
        assert!(v < last || k == 0);
        last = v;
    }
    // Flux = numerical integral of the pattern.
    let n = 20_000;
    let mut flux = 0.0;
    for k in 0..n {
        let th = (k as f64 + 0.5) / n as f64 * std::f64::consts::FRAC_PI_2;
        flux += m.radiant_intensity_w_per_sr(0.1, th)
            * 2.0
            * std::f64::consts::PI
            * th.sin()
            * std::f64::consts::FRAC_PI_2
            / n as f64;
    }
    assert!((flux / m.radiant_flux_w(0.1) - 1.0).abs() < 1e-6);
    assert!((m.lambert_order() - 0.805).abs() < 0.01);
}

#[test]
fn emission_angle_of_a_ceiling_led() {
    let c = Ceiling::unc_default();
    let led = c.led(LedId(0));
    let below = led.position_m - Vector3::new(0.0, 0.0, 1.0);
    assert!(led.emission_angle_rad(&below).abs() < 1e-12);
    let side = led.position_m + Vector3::new(1.0, 0.0, -1.0);
    assert!((led.emission_angle_rad(&side) - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
}
