//! Thread-pool tuning shared by the binary and the benchmarks (so both measure the same).

/// The environment variable candle reads, once, when it starts its CPU thread pool.
pub const CANDLE_SPIN_VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// Spin rounds of candle's pool workers after each op before they park, for the
/// pipeline's stage processes (candle's default: 25,000, about half a millisecond).
/// There the spinning workers of one stage take the cores from the other stages on
/// the same machine. Measured (`bench pipeline --pairs 50` with `method = "learned"`,
/// 2 cores, one run each): the pipeline took 26.3 / 27.2 / 25.9 s at 25,000, 20.3 / 22.0
/// s at 500, 18.8 / 19.7 s at 50. A process alone on its cores is better off spinning:
/// `bench model --train-gt` 760 / 829 ms a training step at 25,000, 867 / 897 ms at 50
/// (inference 292-302 / 311-317 ms), so `register`, `train` and the benches keep
/// candle's default.
pub const CANDLE_SPIN_LIMIT: u32 = 50;

/// Sets [`CANDLE_SPIN_VAR`] to [`CANDLE_SPIN_LIMIT`] unless the user has set it: for
/// processes that share their cores with other busy processes (the stage processes).
/// Call it in `main` before any thread starts (the environment is not thread-safe) and
/// before the first candle op (candle reads the variable once).
pub fn tune_thread_pools() {
    if std::env::var_os(CANDLE_SPIN_VAR).is_none() {
        std::env::set_var(CANDLE_SPIN_VAR, CANDLE_SPIN_LIMIT.to_string());
    }
}
