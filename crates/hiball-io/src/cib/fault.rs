//! A fault-injecting byte stream for testing the CIB link: it wraps a stream and, frame by
//! frame (it splits on the `0x00` delimiter), corrupts, truncates, duplicates, reorders or drops
//! what passes through, from one seeded generator; it can also cut the link after a number of
//! frames, as a pulled cable would. Used by the tests and by `hiball cib-device --fault-rate`.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::host::CibStream;

/// Probability of each fault per frame (each in `[0, 1]`; their sum at most 1).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultRates {
    /// Flip one random bit of one random byte.
    pub corrupt: f64,
    /// Cut the frame short (keeping its delimiter half of the time, so it merges with the next
    /// frame otherwise).
    pub truncate: f64,
    /// Send the frame twice.
    pub duplicate: f64,
    /// Hold the frame back and send it after the next one.
    pub reorder: f64,
    /// Lose the frame.
    pub drop: f64,
}

impl FaultRates {
    /// The same probability `p` for each of the five faults (so `5 p` of frames are hit).
    pub fn uniform(p: f64) -> FaultRates {
        FaultRates { corrupt: p, truncate: p, duplicate: p, reorder: p, drop: p }
    }
    /// Checks every rate is in `[0, 1]` and their sum at most 1.
    pub fn validate(&self) -> hiball_models::Result<()> {
        let all = [self.corrupt, self.truncate, self.duplicate, self.reorder, self.drop];
        if all.iter().any(|p| !(0.0..=1.0).contains(p)) || all.iter().sum::<f64>() > 1.0 + 1e-12 {
            return Err(hiball_models::Error::invalid("fault rates", format!("each must be in [0, 1] and their sum at most 1, got {self:?}")));
        }
        Ok(())
    }
}

/// How many faults were injected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FaultCounts {
    /// Frames that passed through (in either direction).
    pub frames: u64,
    /// Frames corrupted.
    pub corrupted: u64,
    /// Frames truncated.
    pub truncated: u64,
    /// Frames duplicated.
    pub duplicated: u64,
    /// Frames reordered.
    pub reordered: u64,
    /// Frames dropped.
    pub dropped: u64,
}

struct Direction {
    rates: FaultRates,
    frame: Vec<u8>,
    held: Option<Vec<u8>>,
}

impl Direction {
    fn new(rates: FaultRates) -> Self {
        Direction { rates, frame: Vec::new(), held: None }
    }

    /// The frame just completed (delimiter included) → the bytes to pass on.
    fn process(&mut self, rng: &mut ChaCha8Rng, counts: &mut FaultCounts, out: &mut Vec<u8>) {
        let frame = std::mem::take(&mut self.frame);
        counts.frames += 1;
        let r = &self.rates;
        let x: f64 = rng.gen();
        let mut emit_held = true;
        // Cumulative thresholds: corrupt | truncate | duplicate | reorder | drop | pass.
        let t_corrupt = r.corrupt;
        let t_truncate = t_corrupt + r.truncate;
        let t_duplicate = t_truncate + r.duplicate;
        let t_reorder = t_duplicate + r.reorder;
        let t_drop = t_reorder + r.drop;
        if x < t_corrupt && frame.len() > 1 {
            let mut f = frame;
            let i = rng.gen_range(0..f.len() - 1);
            f[i] ^= 1 << rng.gen_range(0..8);
            counts.corrupted += 1;
            out.extend_from_slice(&f);
        } else if x < t_truncate && frame.len() > 2 {
            let keep = rng.gen_range(1..frame.len() - 1);
            out.extend_from_slice(&frame[..keep]);
            if rng.gen::<bool>() {
                out.push(0);
            }
            counts.truncated += 1;
        } else if x < t_duplicate {
            out.extend_from_slice(&frame);
            out.extend_from_slice(&frame);
            counts.duplicated += 1;
        } else if x < t_reorder && self.held.is_none() {
            self.held = Some(frame);
            counts.reordered += 1;
            emit_held = false;
        } else if x < t_drop {
            counts.dropped += 1;
        } else {
            out.extend_from_slice(&frame);
        }
        if emit_held {
            if let Some(h) = self.held.take() {
                out.extend_from_slice(&h);
            }
        }
    }
}

/// A stream that injects faults into the frames written to it (`tx`) and read from it (`rx`).
pub struct FaultyStream<S> {
    inner: Option<S>,
    tx: Direction,
    rx: Direction,
    rx_ready: VecDeque<u8>,
    rng: ChaCha8Rng,
    counts: FaultCounts,
    cut_after_frames: Option<u64>,
    frames_written: u64,
}

impl<S: Read + Write> FaultyStream<S> {
    /// Wrap `inner`: faults at `tx` rates on what is written, `rx` rates on what is read, drawn
    /// from a generator seeded with `seed`.
    pub fn new(inner: S, tx: FaultRates, rx: FaultRates, seed: u64) -> Self {
        FaultyStream {
            inner: Some(inner),
            tx: Direction::new(tx),
            rx: Direction::new(rx),
            rx_ready: VecDeque::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            counts: FaultCounts::default(),
            cut_after_frames: None,
            frames_written: 0,
        }
    }

    /// Cut the link (drop the inner stream, closing it) once `n` frames have been written.
    pub fn cut_after(mut self, n: u64) -> Self {
        self.cut_after_frames = Some(n);
        self
    }

    /// Faults injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    fn cut() -> io::Error {
        io::Error::new(io::ErrorKind::ConnectionReset, "link cut (fault injection)")
    }
}

impl<S: Read + Write> Write for FaultyStream<S> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.inner.is_none() {
            return Err(Self::cut());
        }
        let mut out = Vec::new();
        for &b in buf {
            self.tx.frame.push(b);
            if b == 0 {
                self.tx.process(&mut self.rng, &mut self.counts, &mut out);
                self.frames_written += 1;
            }
        }
        let inner = self.inner.as_mut().ok_or_else(Self::cut)?;
        inner.write_all(&out)?;
        if self.cut_after_frames.is_some_and(|n| self.frames_written >= n) {
            self.inner = None;
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        match &mut self.inner {
            Some(s) => s.flush(),
            None => Err(Self::cut()),
        }
    }
}

impl<S: Read + Write> Read for FaultyStream<S> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            if !self.rx_ready.is_empty() {
                let n = buf.len().min(self.rx_ready.len());
                for (slot, b) in buf.iter_mut().zip(self.rx_ready.drain(..n)) {
                    *slot = b;
                }
                return Ok(n);
            }
            let inner = self.inner.as_mut().ok_or_else(Self::cut)?;
            let mut tmp = [0u8; 4096];
            let n = inner.read(&mut tmp)?;
            if n == 0 {
                return Ok(0);
            }
            let mut out = Vec::new();
            for &b in &tmp[..n] {
                self.rx.frame.push(b);
                if b == 0 {
                    self.rx.process(&mut self.rng, &mut self.counts, &mut out);
                }
            }
            self.rx_ready.extend(out);
        }
    }
}

impl<S: CibStream> CibStream for FaultyStream<S> {
    fn set_read_timeout(&mut self, timeout: Option<Duration>) -> io::Result<()> {
        match &mut self.inner {
            Some(s) => s.set_read_timeout(timeout),
            None => Err(Self::cut()),
        }
    }
}
