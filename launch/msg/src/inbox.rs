//! Blocking waits over several input channels: an iceoryx2 `WaitSet` on their listeners.

use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use super::channel::TensorSubscriber;
use super::error::MsgError;

/// Why [`Inbox::wait`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// A wake-up arrived on at least one input (or the timeout passed): poll the subscribers.
    Ready,
    /// SIGINT or SIGTERM: stop.
    Stop,
}

/// What a wait's result means: only SIGINT / SIGTERM stop a stage. An interrupted wait
/// (EINTR) is a spurious wake: Linux ends epoll and timed waits with EINTR when a stopped
/// process is resumed with SIGCONT, even with no handler installed, and a stage that took
/// that for a stop request exited 0 after every SIGSTOP / SIGCONT.
fn wake_of(result: WaitSetRunResult) -> Wake {
    match result {
        WaitSetRunResult::TerminationRequest => Wake::Stop,
        _ => Wake::Ready,
    }
}

/// Waits on the event services of a stage's inputs without spinning.
pub struct Inbox {
    waitset: WaitSet<ipc::Service>,
}

impl Inbox {
    pub fn new() -> Result<Self, MsgError> {
        Self::create(SignalHandlingMode::HandleTerminationRequests)
    }

    /// An inbox whose waits leave SIGINT/SIGTERM alone (see [`IpcNode::without_signals`]).
    ///
    /// [`IpcNode::without_signals`]: super::IpcNode::without_signals
    pub fn without_signals() -> Result<Self, MsgError> {
        Self::create(SignalHandlingMode::Disabled)
    }

    fn create(signals: SignalHandlingMode) -> Result<Self, MsgError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(signals)
            .create::<ipc::Service>()
            .map_err(|e| MsgError::ipc("inbox", "waitset create", e))?;
        Ok(Inbox { waitset })
    }

    /// Blocks until a wake-up on any of `inputs`, a stop signal, or `timeout`; drains every
    /// input's pending wake-ups before returning (so the next wait blocks again).
    pub fn wait(&self, inputs: &[&TensorSubscriber], timeout: Duration) -> Result<Wake, MsgError> {
        let mut guards = Vec::with_capacity(inputs.len());
        for input in inputs {
            let guard = self
                .waitset
                .attach_notification(&input.listener)
                .map_err(|e| MsgError::ipc(&input.channel, "waitset attach", e))?;
            guards.push(guard);
        }
        let result = self
            .waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| MsgError::ipc("inbox", "waitset wait", e))?;
        drop(guards);
        for input in inputs {
            input.drain_events();
        }
        Ok(wake_of(result))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_termination_request_stops() {
        assert_eq!(wake_of(WaitSetRunResult::TerminationRequest), Wake::Stop);
        assert_eq!(wake_of(WaitSetRunResult::Interrupt), Wake::Ready);
        assert_eq!(wake_of(WaitSetRunResult::AllEventsHandled), Wake::Ready);
    }
}
