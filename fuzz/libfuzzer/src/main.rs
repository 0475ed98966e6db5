//! `FUZZ_TARGET=<target> d3former-fuzz [libFuzzer options] CORPUS`: libFuzzer on one target
//! of `d3former_fuzz::TARGETS`.
#![no_main]

use std::sync::OnceLock;

fn target() -> &'static str {
    static TARGET: OnceLock<String> = OnceLock::new();
    TARGET.get_or_init(|| {
        let t = std::env::var("FUZZ_TARGET").unwrap_or_default();
        assert!(
            d3former_fuzz::TARGETS.contains(&t.as_str()),
            "FUZZ_TARGET={t:?}: one of {:?}",
            d3former_fuzz::TARGETS
        );
        t
    })
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    d3former_fuzz::run(target(), data);
});
