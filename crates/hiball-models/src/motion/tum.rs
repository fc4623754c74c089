//! TUM trajectory files (Sturm et al., IROS 2012, the TUM RGB-D benchmark's format).
//!
//! One pose per line, `timestamp tx ty tz qx qy qz qw`, separated by spaces or tabs: seconds,
//! metres, a unit Hamilton quaternion with **w last**, the pose `world_from_body` of the moving
//! sensor. `#` starts a comment (to the end of the line); blank lines are allowed.
//!
//! Reading checks every line and names the file, the 1-based line and what is wrong:
//! - a line must have exactly 8 fields, each a finite number (NaN and ±inf are refused);
//! - the quaternion's norm must be within [`QUAT_NORM_TOLERANCE`] of 1; within it the quaternion
//!   is renormalised (files written with 4–7 decimals are off by up to ~1e-4);
//! - time must increase strictly. A timestamp equal to the previous one (a mocap exporter that
//!   repeats a frame on a stall, two files pasted together) is an *error* naming both lines, as is
//!   a smaller one (a concatenated or shuffled file): either way the file holds two poses for one
//!   instant, and no silent choice between them is safe.
//!
//! Quaternion signs are made continuous on reading and on writing (each `q` is flipped if its
//! dot product with the previous one is negative; `q` and `-q` are the same rotation), so the
//! components can be filtered and interpolated directly.
//!
//! A file [`write_tum`] (or `hiball simulate --out`) writes ends with a checksum comment line
//! (`# hiball-checksum: crc32c:…`, [`crate::files`]); [`read_tum`] refuses a file whose checksum
//! does not match and reads one without the line (hand-made, or from another program) as it is.
//!
//! Writing uses Rust's shortest round-trip formatting of `f64` for every field, so
//! [`write_tum`] followed by [`read_tum`] gives back bit-identical values.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::Trajectory;
use crate::error::{write_atomic, Error, Result};

/// Largest accepted `| |q| - 1 |` of a quaternion in a file; smaller errors are renormalised.
/// Chosen: four-decimal files are off by at most ~2e-4, while a wrong column or a corrupted
/// number is off by far more than 1e-3.
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;

/// What [`parse_tum_detailed`] did besides parsing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TumReadReport {
    /// How many quaternions were renormalised (norm off by more than 1e-12).
    pub renormalised: usize,
}

/// Read a TUM trajectory file (at most [`crate::files::MAX_TRAJECTORY_BYTES`], UTF-8, its
/// checksum line checked if it has one). Errors name the file, the line and what is wrong.
pub fn read_tum(path: impl AsRef<Path>) -> Result<Trajectory> {
    let path = path.as_ref();
    let src = crate::files::read_text(path, "trajectory", crate::files::MAX_TRAJECTORY_BYTES)?;
    let name = path.display().to_string();
    let (body, _) = crate::files::check_text(&src, &name, "trajectory")?;
    parse_tum(body, &name)
}

/// Parse TUM text; `source_name` is used in error messages (a file name, `"<string>"`, ...).
pub fn parse_tum(src: &str, source_name: &str) -> Result<Trajectory> {
    parse_tum_detailed(src, source_name).map(|(t, _)| t)
}

/// [`parse_tum`], also reporting renormalised quaternions.
pub fn parse_tum_detailed(src: &str, source_name: &str) -> Result<(Trajectory, TumReadReport)> {
    let mut t_s: Vec<f64> = Vec::new();
    let mut poses: Vec<Isometry3<f64>> = Vec::new();
    let mut report = TumReadReport::default();
    let mut prev_line = 0usize;
    for (i, raw_line) in src.lines().enumerate() {
        let line_no = i + 1;
        let content = match raw_line.find('#') {
            Some(k) => &raw_line[..k],
            None => raw_line,
        };
        let fields: Vec<&str> = content.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let err = |msg: String| Error::parse(source_name, line_no, msg);
        if fields.len() != 8 {
            return Err(err(format!(
                "expected 8 fields `t tx ty tz qx qy qz qw`, found {}",
                fields.len()
            )));
        }
        const NAMES: [&str; 8] = ["t", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
        let mut v = [0.0f64; 8];
        for (k, f) in fields.iter().enumerate() {
            let x: f64 = f
                .parse()
                .map_err(|_| err(format!("field {} ({}) is not a number: {:?}", k + 1, NAMES[k], f)))?;
            if !x.is_finite() {
                return Err(err(format!("field {} ({}) is not finite: {}", k + 1, NAMES[k], f)));
            }
            v[k] = x;
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        let norm = q.norm();
        if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
            return Err(err(format!(
                "quaternion (qx qy qz qw) has norm {norm:.6}, not 1 (tolerance {QUAT_NORM_TOLERANCE})"
            )));
        }
        let mut q = if (norm - 1.0).abs() > 1e-12 {
            report.renormalised += 1;
            UnitQuaternion::new_normalize(q)
        } else {
            UnitQuaternion::new_unchecked(q)
        };
        if let Some(&t_prev) = t_s.last() {
            if v[0] == t_prev {
                return Err(err(format!(
                    "time {} repeats the timestamp of line {prev_line}; timestamps must increase (one pose per instant)",
                    fields[0]
                )));
            }
            if v[0] < t_prev {
                return Err(err(format!(
                    "time {} is earlier than {} on line {prev_line}; timestamps must increase",
                    fields[0], t_prev
                )));
            }
        }
        if let Some(p) = poses.last() {
            if p.rotation.coords.dot(&q.coords) < 0.0 {
                q = UnitQuaternion::new_unchecked(-q.into_inner());
            }
        }
        t_s.push(v[0]);
        poses.push(Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), q));
        prev_line = line_no;
    }
    if t_s.is_empty() {
        return Err(Error::parse(source_name, 0, "no poses (every line is blank or a comment)"));
    }
    Ok((Trajectory { t_s, poses }, report))
}

/// Format a trajectory as TUM text (header comment, then one pose per line, shortest
/// round-trip digits, quaternion signs made continuous).
pub fn format_tum(traj: &Trajectory) -> String {
    let mut s = String::with_capacity(64 + traj.t_s.len() * 120);
    s.push_str("# timestamp tx ty tz qx qy qz qw  (s, m, Hamilton unit quaternion, w last; world_from_body)\n");
    let mut prev: Option<Quaternion<f64>> = None;
    for (t, p) in traj.t_s.iter().zip(&traj.poses) {
        let mut q = *p.rotation.quaternion();
        if let Some(qp) = prev {
            if qp.coords.dot(&q.coords) < 0.0 {
                q = -q;
            }
        }
        prev = Some(q);
        let x = &p.translation.vector;
        // Writing to a String cannot fail.
        let _ = writeln!(s, "{} {} {} {} {} {} {} {}", t, x[0], x[1], x[2], q.i, q.j, q.k, q.w);
    }
    s
}

/// Write a trajectory as a TUM file, atomically (a reader never sees a half-written file).
pub fn write_tum(path: impl AsRef<Path>, traj: &Trajectory) -> Result<()> {
    traj.validate("trajectory")?;
    write_atomic(path, crate::files::seal_text(&format_tum(traj)).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(r: Result<Trajectory>) -> String {
        match r {
            Err(e) => e.to_string(),
            Ok(_) => panic!("expected an error"),
        }
    }

    #[test]
    fn parses_comments_blanks_and_renormalises() {
        let src = "# header\n\n1.0 1 2 3 0 0 0 1.0001  # trailing\n\t2.0\t1 2 3 0 0 0 -1\n";
        let (t, rep) = parse_tum_detailed(src, "x.tum").unwrap();
        assert_eq!(t.t_s, vec![1.0, 2.0]);
        assert_eq!(rep.renormalised, 1);
        assert!((t.poses[0].rotation.w - 1.0).abs() < 1e-15);
        // sign made continuous: the second quaternion was written as -identity
        assert!(t.poses[1].rotation.w > 0.0);
    }

    #[test]
    fn errors_name_file_line_and_problem() {
        let m = msg(parse_tum("# c\n1 2 3\n", "a.tum"));
        assert!(m.starts_with("a.tum:2:") && m.contains("8 fields"), "{m}");
        let m = msg(parse_tum("0 0 0 0 0 0 0 1\n1 0 0 x 0 0 0 1\n", "b.tum"));
        assert!(m.starts_with("b.tum:2:") && m.contains("tz") && m.contains("not a number"), "{m}");
        let m = msg(parse_tum("0 0 0 NaN 0 0 0 1\n", "c.tum"));
        assert!(m.starts_with("c.tum:1:") && m.contains("not finite"), "{m}");
        let m = msg(parse_tum("0 0 0 0 0 0 0 inf\n", "c.tum"));
        assert!(m.contains("not finite"), "{m}");
        let m = msg(parse_tum("0 0 0 0 0 0 0.5 0.5\n", "d.tum"));
        assert!(m.starts_with("d.tum:1:") && m.contains("norm"), "{m}");
        let m = msg(parse_tum("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "e.tum"));
        assert!(m.starts_with("e.tum:2:") && m.contains("earlier"), "{m}");
        let m = msg(parse_tum("# nothing\n\n", "f.tum"));
        assert!(m.starts_with("f.tum:0:") && m.contains("no poses"), "{m}");
    }

    #[test]
    fn duplicate_timestamps_refused_naming_both_lines() {
        let src = "0 0 0 0 0 0 0 1\n# stall\n1 0 0 0 0 0 0 1\n1 9 9 9 0 0 0 1\n2 0 0 0 0 0 0 1\n";
        let m = msg(parse_tum(src, "g.tum"));
        assert!(m.starts_with("g.tum:4:") && m.contains("repeats the timestamp of line 3"), "{m}");
    }

    #[test]
    fn a_written_file_ends_with_its_checksum_and_a_changed_digit_is_refused() {
        // Defect: a one-digit change in a TUM file was accepted silently.
        let traj = parse_tum("0 1 2 3 0 0 0 1\n0.5 1 2 3.25 0 0 0 1\n", "mem").unwrap();
        let dir = std::env::temp_dir().join(format!("hiball-tum-{}-{:x}", std::process::id(), rand::random::<u32>()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.tum");
        write_tum(&p, &traj).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.lines().last().unwrap().starts_with(crate::files::CHECKSUM_PREFIX), "{text}");
        assert_eq!(read_tum(&p).unwrap().t_s, traj.t_s);
        std::fs::write(&p, text.replacen("3.25", "3.35", 1)).unwrap();
        let m = read_tum(&p).unwrap_err().to_string();
        assert!(m.contains("a.tum:") && m.contains("checksum does not match"), "{m}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn read_missing_file_is_io_error() {
        let e = read_tum("/nonexistent/dir/x.tum").unwrap_err();
        assert!(matches!(e, Error::Io { .. }));
    }

    proptest::proptest! {
        #[test]
        fn round_trip_is_bit_exact(
            n in 1usize..40,
            t0 in -1.0e9f64..2.0e9,
            seed in proptest::prelude::any::<u64>(),
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut t = t0;
            let mut traj = Trajectory { t_s: vec![], poses: vec![] };
            for _ in 0..n {
                t += rng.gen_range(1e-3..1.0);
                let q = UnitQuaternion::from_quaternion(Quaternion::new(
                    rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0) + 1e-3));
                traj.t_s.push(t);
                traj.poses.push(Isometry3::from_parts(
                    Translation3::new(rng.gen_range(-1e3..1e3), rng.gen::<f64>(), -rng.gen::<f64>() * 1e-7),
                    q));
            }
            let back = parse_tum(&format_tum(&traj), "rt").unwrap();
            proptest::prop_assert_eq!(&back.t_s, &traj.t_s);
            for (a, b) in back.poses.iter().zip(&traj.poses) {
                proptest::prop_assert_eq!(a.translation.vector, b.translation.vector);
                let (qa, qb) = (a.rotation.coords, b.rotation.coords);
                proptest::prop_assert!(qa == qb || qa == -qb);
            }
        }
    }
}
