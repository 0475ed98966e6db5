//! Channels: an iceoryx2 publish-subscribe service of `[Block64]` with a [`MsgHeader`] user
//! header, paired with an event service of the same name plus `/ev` that wakes consumers.
//!
//! Every pipeline gets its own iceoryx2 [`Config`] ([`pipeline_config`]): its own file prefix
//! in `/dev/shm` and its own root directory, so parallel pipelines never see each other and
//! [`remove_pipeline_files`] can remove every file one pipeline left behind.

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;

use super::error::MsgError;
use super::header::{Block64, MsgHeader};
use super::layout::Layout;
use super::view::MsgView;
use super::writer::{blocks_as_bytes, write_table, TensorWriter};

type Ipc = ipc::Service;

/// Quality of service of one channel; every opener of a channel must use the same values.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Qos {
    /// Samples a subscriber can hold before the publisher blocks (lossless) or overwrites (live).
    pub buffer: usize,
    /// `true`: backpressure, nothing dropped. `false`: latest wins (oldest sample overwritten).
    pub lossless: bool,
    /// First segment size of a publisher, bytes; it grows (power of two) when a larger message comes.
    pub initial_max_bytes: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
}

impl Default for Qos {
    fn default() -> Self {
        Qos {
            buffer: 4,
            lossless: true,
            initial_max_bytes: 1 << 16,
            max_publishers: 4,
            max_subscribers: 4,
        }
    }
}

/// The iceoryx2 config of pipeline `pipeline_id` (ASCII letters, digits, `-`, `_`).
pub fn pipeline_config(pipeline_id: &str) -> Result<Config, MsgError> {
    let mut config = Config::default();
    let err = |what: &str, e: SemanticStringError| {
        MsgError::ipc(pipeline_id, "config", format!("{what}: {e:?}"))
    };
    config.global.prefix =
        FileName::new(format!("d3f_{pipeline_id}_").as_bytes()).map_err(|e| err("prefix", e))?;
    let root = pipeline_root(pipeline_id);
    let root = format!("{}/", root.display());
    config
        .global
        .set_root_path(&Path::new(root.as_bytes()).map_err(|e| err("root path", e))?);
    Ok(config)
}

/// The directory iceoryx2 keeps pipeline `pipeline_id`'s node and service files in.
pub fn pipeline_root(pipeline_id: &str) -> PathBuf {
    std::env::temp_dir().join("d3former-iox2").join(pipeline_id)
}

/// Creates the pipeline's iceoryx2 root owner-only (0700) before iceoryx2 puts its node and
/// service files there: another user must not open, list or remove a pipeline's services.
fn private_root(pipeline_id: &str) -> Result<(), MsgError> {
    use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
    let root = pipeline_root(pipeline_id);
    let fail = |e: std::io::Error| {
        MsgError::ipc(
            pipeline_id,
            "iceoryx2 root",
            format!("{}: {e}", root.display()),
        )
    };
    if let Some(parent) = root.parent() {
        std::fs::create_dir_all(parent).map_err(fail)?;
    }
    match std::fs::DirBuilder::new().mode(0o700).create(&root) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).map_err(fail)
        }
        Err(e) => Err(fail(e)),
    }
}

/// iceoryx2 creates its domain-wide node counter (`<prefix>...global_mgmt` in `/dev/shm`)
/// readable and writable by everyone, so that any user's process can join a domain. A
/// pipeline's domain is its own and all its processes run as one user: make it 0600, as
/// every other file of the pipeline is. Best effort (the file is not security-relevant to
/// iceoryx2's own checks, and a racing second node may already have done it).
fn restrict_global_segment(pipeline_id: &str) {
    use std::os::unix::fs::PermissionsExt;
    let prefix = format!("d3f_{pipeline_id}_");
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    for entry in dir.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with(&prefix) && name.ends_with(".global_mgmt") {
            let _ = std::fs::set_permissions(entry.path(), std::fs::Permissions::from_mode(0o600));
        }
    }
}

/// Removes every shared-memory file and every iceoryx2 file of pipeline `pipeline_id`.
/// Only call when no process of that pipeline is alive. Returns how many entries it removed.
pub fn remove_pipeline_files(pipeline_id: &str) -> usize {
    let prefix = format!("d3f_{pipeline_id}_");
    let mut removed = 0;
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for entry in dir.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix)
                && std::fs::remove_file(entry.path()).is_ok()
            {
                removed += 1;
            }
        }
    }
    let root = pipeline_root(pipeline_id);
    if root.exists() && std::fs::remove_dir_all(&root).is_ok() {
        removed += 1;
    }
    removed
}

/// One iceoryx2 node of a pipeline (one per process).
pub struct IpcNode {
    pub node: Node<Ipc>,
    pub pipeline_id: String,
}

impl IpcNode {
    /// Creates a node named `name` that turns SIGINT/SIGTERM into a stop request.
    pub fn new(pipeline_id: &str, name: &str) -> Result<Self, MsgError> {
        Self::create(
            pipeline_id,
            name,
            SignalHandlingMode::HandleTerminationRequests,
        )
    }

    /// A node that leaves SIGINT/SIGTERM alone. iceoryx2 keeps one "last signal" per
    /// process and a stop check consumes it, so in a process with several nodes (the
    /// launcher's link threads, a node's parts) only one may watch for signals.
    pub fn without_signals(pipeline_id: &str, name: &str) -> Result<Self, MsgError> {
        Self::create(pipeline_id, name, SignalHandlingMode::Disabled)
    }

    fn create(
        pipeline_id: &str,
        name: &str,
        signals: SignalHandlingMode,
    ) -> Result<Self, MsgError> {
        let config = pipeline_config(pipeline_id)?;
        private_root(pipeline_id)?;
        let node_name = NodeName::new(name).map_err(|e| MsgError::ipc(name, "node name", e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(signals)
            .create::<Ipc>()
            .map_err(|e| MsgError::ipc(name, "node create", e))?;
        restrict_global_segment(pipeline_id);
        Ok(IpcNode {
            node,
            pipeline_id: pipeline_id.to_string(),
        })
    }

    /// True once SIGINT or SIGTERM arrived. An interrupted sleep (EINTR, e.g. the SIGCONT
    /// that resumes a stopped process) is not a stop request.
    pub fn stop_requested(&self) -> bool {
        matches!(
            self.node.wait(Duration::ZERO),
            Err(iceoryx2::node::NodeWaitFailure::TerminationRequest)
        )
    }

    /// Removes the resources of dead nodes (processes killed without cleanup); returns how many.
    pub fn cleanup_dead_nodes(&self) -> usize {
        let state = self.node.try_cleanup_dead_nodes();
        state.cleanups as usize
    }

    fn services(
        &self,
        channel: &str,
        qos: &Qos,
    ) -> Result<(PortFactoryPs, PortFactoryEv), MsgError> {
        let name = ServiceName::new(&format!("d3former/{channel}"))
            .map_err(|e| MsgError::ipc(channel, "service name", e))?;
        let ev_name = ServiceName::new(&format!("d3former/{channel}/ev"))
            .map_err(|e| MsgError::ipc(channel, "service name", e))?;
        let ps = self
            .node
            .service_builder(&name)
            .publish_subscribe::<[Block64]>()
            .user_header::<MsgHeader>()
            .enable_safe_overflow(!qos.lossless)
            .subscriber_max_buffer_size(qos.buffer)
            .history_size(0)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .open_or_create()
            .map_err(|e| MsgError::ipc(channel, "publish-subscribe open", e))?;
        let ev = self
            .node
            .service_builder(&ev_name)
            .event()
            .max_notifiers(qos.max_publishers + 2)
            .max_listeners(qos.max_subscribers + 2)
            .open_or_create()
            .map_err(|e| MsgError::ipc(channel, "event open", e))?;
        Ok((ps, ev))
    }

    pub fn publisher(&self, channel: &str, qos: &Qos) -> Result<TensorPublisher, MsgError> {
        let (ps, ev) = self.services(channel, qos)?;
        let backpressure = if qos.lossless {
            BackpressureStrategy::RetryUntilDelivered
        } else {
            BackpressureStrategy::DiscardData
        };
        let publisher = ps
            .publisher_builder()
            .initial_max_slice_len(qos.initial_max_bytes.div_ceil(64).max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(backpressure)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| MsgError::ipc(channel, "publisher create", e))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| MsgError::ipc(channel, "notifier create", e))?;
        Ok(TensorPublisher {
            channel: channel.to_string(),
            publisher,
            notifier,
        })
    }

    pub fn subscriber(&self, channel: &str, qos: &Qos) -> Result<TensorSubscriber, MsgError> {
        let (ps, ev) = self.services(channel, qos)?;
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(qos.buffer)
            .create()
            .map_err(|e| MsgError::ipc(channel, "subscriber create", e))?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| MsgError::ipc(channel, "listener create", e))?;
        Ok(TensorSubscriber {
            channel: channel.to_string(),
            subscriber,
            listener,
        })
    }
}

type PortFactoryPs =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [Block64], MsgHeader>;
type PortFactoryEv = iceoryx2::service::port_factory::event::PortFactory<Ipc>;

/// The sending end of a channel.
pub struct TensorPublisher {
    pub channel: String,
    publisher: Publisher<Ipc, [Block64], MsgHeader>,
    notifier: Notifier<Ipc>,
}

/// A loaned sample with its layout; fill [`OutMsg::writer`] and [`OutMsg::header_mut`], then send.
pub struct OutMsg {
    sample: SampleMut<Ipc, [Block64], MsgHeader>,
    layout: Layout,
}

impl OutMsg {
    pub fn header_mut(&mut self) -> &mut MsgHeader {
        self.sample.user_header_mut()
    }

    /// In-place views of the tensors (padding is already zeroed).
    pub fn writer(&mut self) -> TensorWriter<'_> {
        TensorWriter::wrap(self.sample.payload_mut(), &self.layout)
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }
}

impl TensorPublisher {
    /// Loans a sample sized for `layout` and writes its table into the header.
    pub fn loan(&self, layout: Layout) -> Result<OutMsg, MsgError> {
        let mut uninit = self
            .publisher
            .loan_slice_uninit(layout.blocks())
            .map_err(|e| MsgError::ipc(&self.channel, "loan", e))?;
        *uninit.user_header_mut() = MsgHeader::default();
        write_table(uninit.user_header_mut(), &layout);
        // SAFETY: iceoryx2 data segments are shared-memory files the kernel zero-fills on
        // creation and that are only ever written with initialised bytes, so every byte of a
        // loaned chunk is initialised; `TensorWriter::new` zeroes the padding of this layout.
        let mut sample = unsafe { uninit.assume_init() };
        TensorWriter::new(sample.payload_mut(), &layout);
        Ok(OutMsg { sample, layout })
    }

    /// The id iceoryx2 gives this publisher (what [`Received::publisher_id`] reports).
    pub fn id(&self) -> u128 {
        self.publisher.id().value()
    }

    /// Sends a message that came as a frame from another host ([`super::split_frame`]):
    /// one copy into a loaned sample, then sent as [`TensorPublisher::send`] does; returns
    /// the message's header. Only the framing is checked here; the consumer validates the
    /// message like any other.
    /// `edit` may change the header first (a link converts its times to this host's clock).
    pub fn send_frame(
        &self,
        frame: &[u8],
        edit: impl FnOnce(&mut MsgHeader),
    ) -> Result<MsgHeader, MsgError> {
        let (mut header, payload) = super::frame::split_frame(&self.channel, frame)?;
        edit(&mut header);
        let blocks = payload.len() / std::mem::size_of::<Block64>();
        let mut uninit = self
            .publisher
            .loan_slice_uninit(blocks)
            .map_err(|e| MsgError::ipc(&self.channel, "loan", e))?;
        *uninit.user_header_mut() = header;
        // SAFETY: as in `loan`, every byte of a loaned chunk is initialised (zero-filled
        // shared memory, only ever written with initialised bytes); the copy below then
        // overwrites the whole payload.
        let mut sample = unsafe { uninit.assume_init() };
        super::writer::blocks_as_bytes_mut(sample.payload_mut()).copy_from_slice(payload);
        sample
            .send()
            .map_err(|e| MsgError::ipc(&self.channel, "send", e))?;
        self.notifier
            .notify()
            .map_err(|e| MsgError::ipc(&self.channel, "notify", e))?;
        Ok(header)
    }

    /// Sends the message and wakes the consumers; returns how many subscribers got it.
    pub fn send(&self, msg: OutMsg) -> Result<usize, MsgError> {
        let n = msg
            .sample
            .send()
            .map_err(|e| MsgError::ipc(&self.channel, "send", e))?;
        self.notifier
            .notify()
            .map_err(|e| MsgError::ipc(&self.channel, "notify", e))?;
        Ok(n)
    }
}

/// A received, not yet validated message.
pub struct Received {
    pub channel: String,
    sample: Sample<Ipc, [Block64], MsgHeader>,
}

impl Received {
    pub fn header(&self) -> &MsgHeader {
        self.sample.user_header()
    }

    /// The publisher that sent it ([`TensorPublisher::id`]).
    pub fn publisher_id(&self) -> u128 {
        self.sample.header().publisher_id().value()
    }

    /// The message as a frame for another host ([`super::encode_frame`]), into `out`.
    pub fn to_frame(&self, out: &mut Vec<u8>) {
        super::frame::encode_frame(
            self.sample.user_header(),
            blocks_as_bytes(self.sample.payload()),
            out,
        );
    }

    /// Validates the message (see [`MsgView::parse`]).
    pub fn view(&self) -> Result<MsgView<'_>, MsgError> {
        MsgView::parse(
            &self.channel,
            self.sample.user_header(),
            blocks_as_bytes(self.sample.payload()),
        )
    }
}

/// The receiving end of a channel.
pub struct TensorSubscriber {
    pub channel: String,
    subscriber: Subscriber<Ipc, [Block64], MsgHeader>,
    pub(crate) listener: Listener<Ipc>,
}

impl TensorSubscriber {
    pub fn receive(&self) -> Result<Option<Received>, MsgError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| MsgError::ipc(&self.channel, "receive", e))?;
        Ok(sample.map(|sample| Received {
            channel: self.channel.clone(),
            sample,
        }))
    }

    /// Consumes pending wake-ups (call before draining the subscriber, or waits spin).
    pub fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Blocks until a wake-up or `timeout`, then drains all pending wake-ups.
    pub fn wait(&self, timeout: Duration) -> Result<(), MsgError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map(|_| ())
            .map_err(|e| MsgError::ipc(&self.channel, "listener wait", e))
    }
}
