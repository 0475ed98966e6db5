//! The pipeline's benchmarks (`d3former bench ipc | pipeline | soak | overload`): message
//! round trips over iceoryx2 and Zenoh, the pipeline against the in-process registrar, and
//! long or overloaded streams with their memory and latency.

pub mod ipc;
pub mod link;
pub mod overload;
pub mod pipeline;
pub mod soak;
