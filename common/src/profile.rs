//! Named wall-time spans with a FLOP count, for `d3former bench model`'s table.
//!
//! Stages open a [`Span`] around each sub-step (`"fedl.self"`, `"backbone.encoder2_1"`, ...);
//! a dot in a name nests it under its prefix. Recording is off unless [`record`] runs: a
//! span then costs one relaxed atomic load and nothing is allocated, so the spans stay in
//! the inference and training code that users run. Spans are meant for the calling thread
//! of a stage (its sequential steps); a step that fans out over rayon is one span around
//! the whole fan-out.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

static ON: AtomicBool = AtomicBool::new(false);
static RECORDS: Mutex<Vec<SpanRecord>> = Mutex::new(Vec::new());
/// One [`record`] at a time: the records are process-wide.
static SESSION: Mutex<()> = Mutex::new(());

/// One closed span.
#[derive(Clone, Debug, PartialEq)]
pub struct SpanRecord {
    pub name: String,
    pub seconds: f64,
    /// Floating-point operations counted by the stage (multiply-add = 2); 0 = not counted.
    pub flops: u64,
}

/// An open span; it records itself when dropped (only while [`record`] runs).
#[must_use = "a span measures until it is dropped"]
pub struct Span(Option<(String, Instant, u64)>);

/// Opens a span named `name`.
pub fn span(name: &str) -> Span {
    span_with(|| name.to_owned())
}

/// Opens a span whose name is built only while recording (names with an index).
pub fn span_with(name: impl FnOnce() -> String) -> Span {
    if ON.load(Ordering::Relaxed) {
        Span(Some((name(), Instant::now(), 0)))
    } else {
        Span(None)
    }
}

impl Span {
    /// Attaches the FLOPs of the step; `count` is evaluated only while recording.
    pub fn flops(mut self, count: impl FnOnce() -> u64) -> Self {
        if let Some((_, _, f)) = &mut self.0 {
            *f = count();
        }
        self
    }
}

impl Drop for Span {
    fn drop(&mut self) {
        if let Some((name, start, flops)) = self.0.take() {
            let seconds = start.elapsed().as_secs_f64();
            records().push(SpanRecord {
                name,
                seconds,
                flops,
            });
        }
    }
}

fn records() -> std::sync::MutexGuard<'static, Vec<SpanRecord>> {
    RECORDS.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `f` with recording on and returns its result with the spans closed meanwhile, in
/// the order they closed. Concurrent calls wait for each other.
pub fn record<T>(f: impl FnOnce() -> T) -> (T, Vec<SpanRecord>) {
    let _session = SESSION.lock().unwrap_or_else(|e| e.into_inner());
    records().clear();
    ON.store(true, Ordering::Relaxed);
    // Recording is switched off again even if `f` panics.
    struct Off;
    impl Drop for Off {
        fn drop(&mut self) {
            ON.store(false, Ordering::Relaxed);
        }
    }
    let out = {
        let _off = Off;
        f()
    };
    (out, std::mem::take(&mut *records()))
}

/// All spans of one name.
#[derive(Clone, Debug, PartialEq)]
pub struct SpanTotal {
    pub name: String,
    pub calls: usize,
    pub seconds: f64,
    pub flops: u64,
}

/// Per name: calls, total seconds and total FLOPs, in first-closed order.
pub fn totals(records: &[SpanRecord]) -> Vec<SpanTotal> {
    let mut out: Vec<SpanTotal> = Vec::new();
    for r in records {
        match out.iter_mut().find(|o| o.name == r.name) {
            Some(o) => {
                o.calls += 1;
                o.seconds += r.seconds;
                o.flops += r.flops;
            }
            None => out.push(SpanTotal {
                name: r.name.clone(),
                calls: 1,
                seconds: r.seconds,
                flops: r.flops,
            }),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_record_only_inside_record_and_sum_per_name() {
        // Outside `record`: nothing is kept, and the FLOP closure is not run.
        drop(span("outside").flops(|| panic!("counted while not recording")));
        let ((), recs) = record(|| {
            for i in 0..3 {
                let _s = span("a.b").flops(|| 10 * (i + 1));
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
            let _t = span_with(|| format!("c{}", 7));
        });
        assert_eq!(
            recs.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(),
            ["a.b", "a.b", "a.b", "c7"]
        );
        let t = totals(&recs);
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].name.as_str(), t[0].calls, t[0].flops), ("a.b", 3, 60));
        assert!(t[0].seconds >= 0.006, "{}", t[0].seconds);
        assert_eq!((t[1].name.as_str(), t[1].calls, t[1].flops), ("c7", 1, 0));
        // Off again afterwards.
        drop(span("after").flops(|| panic!("counted after record")));
        assert!(record(|| ()).1.is_empty());
    }
}
