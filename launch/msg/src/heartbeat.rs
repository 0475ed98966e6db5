//! Liveness and progress of the stage processes: every stage's main loop beats on one
//! iceoryx2 event service per pipeline, with its slot as the event id; the supervisor
//! listens and kills a stage whose beats stop (a stopped process, an endless loop, a
//! deadlock), which a dead-process check alone never sees.
//!
//! A beat carries no payload: the supervisor notes the time it arrived. Beats come from the
//! loop that does the work (before and after each wait for input), never from a side
//! thread, so a stage that is alive but stuck stops beating too.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use super::channel::IpcNode;
use super::error::MsgError;

type Ipc = ipc::Service;

const SERVICE: &str = "d3former/heartbeat";
/// Highest slot a pipeline may use (one slot per stage process).
pub const MAX_HEARTBEAT_SLOT: usize = 1023;
/// Notifiers the service admits: every stage process, with room for restarts that overlap
/// a dead process's port until it is cleaned.
const MAX_NOTIFIERS: usize = 512;

impl IpcNode {
    fn heartbeat_service(
        &self,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, MsgError> {
        let name =
            ServiceName::new(SERVICE).map_err(|e| MsgError::ipc(SERVICE, "service name", e))?;
        self.node
            .service_builder(&name)
            .event()
            .max_notifiers(MAX_NOTIFIERS)
            .max_listeners(4)
            .event_id_max_value(MAX_HEARTBEAT_SLOT)
            .open_or_create()
            .map_err(|e| MsgError::ipc(SERVICE, "event open", e))
    }

    /// The beating end for the stage process in `slot`.
    pub fn heartbeat(&self, slot: usize) -> Result<Heartbeat, MsgError> {
        if slot > MAX_HEARTBEAT_SLOT {
            return Err(MsgError::ipc(
                SERVICE,
                "heartbeat slot",
                format!("{slot} > {MAX_HEARTBEAT_SLOT}"),
            ));
        }
        let notifier = self
            .heartbeat_service()?
            .notifier_builder()
            .create()
            .map_err(|e| MsgError::ipc(SERVICE, "notifier create", e))?;
        Ok(Heartbeat {
            notifier,
            id: EventId::new(slot),
        })
    }

    /// The listening end (the supervisor).
    pub fn heartbeat_monitor(&self) -> Result<HeartbeatMonitor, MsgError> {
        let listener = self
            .heartbeat_service()?
            .listener_builder()
            .create()
            .map_err(|e| MsgError::ipc(SERVICE, "listener create", e))?;
        Ok(HeartbeatMonitor { listener })
    }
}

/// One stage process's beats.
pub struct Heartbeat {
    notifier: Notifier<Ipc>,
    id: EventId,
}

impl Heartbeat {
    /// One beat. Best effort: a supervisor that is gone cannot listen anyway.
    pub fn beat(&self) {
        let _ = self.notifier.notify_with_custom_event_id(self.id);
    }
}

/// The supervisor's view of every stage's beats.
pub struct HeartbeatMonitor {
    listener: Listener<Ipc>,
}

impl HeartbeatMonitor {
    /// Calls `f(slot)` for every slot that beat since the last call; never blocks.
    pub fn drain(&self, mut f: impl FnMut(usize)) -> Result<(), MsgError> {
        self.listener
            .try_wait(|a| f(a.id.as_value()))
            .map(|_| ())
            .map_err(|e| MsgError::ipc(SERVICE, "listener wait", e))
    }
}
