//! Transport latency: round trips through the tensor-message layer (event wake-ups, no
//! spinning) beside a Unix-socket copy of the same bytes. Both run between two processes:
//! this one and an echo child (`d3former bench ipc-echo`).

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use d3former_msg::{
    IpcNode, Layout, MsgKind, Qos, StageId, TensorName, TensorPublisher, TensorSpec,
    TensorSubscriber,
};

use crate::stats::Summary;

/// `frame_id` of a streamed message (the echo counts it, no reply) and of the message
/// that asks for the count (the echo replies with it in `frame_id`).
const STREAM_ID: u64 = u64::MAX - 1;
const FLUSH_ID: u64 = u64::MAX - 2;

/// Payload sizes of the table, bytes.
pub const SIZES: [usize; 3] = [4 << 10, 1 << 20, 16 << 20];
const WAIT: Duration = Duration::from_secs(5);

fn qos() -> Qos {
    Qos {
        buffer: 2,
        lossless: true,
        initial_max_bytes: SIZES[2] + 64,
        max_publishers: 1,
        max_subscribers: 1,
    }
}

/// Loans a message with one `Bytes` tensor of `len` bytes; the payload is not touched
/// (written in place means: the producer would write its tensor right here).
fn send_bytes(
    publisher: &TensorPublisher,
    len: usize,
    kind: MsgKind,
    seq: u64,
) -> anyhow::Result<()> {
    let layout = Layout::new(
        &publisher.channel,
        &[TensorSpec::u8(TensorName::Bytes, len)],
    )?;
    let mut msg = publisher.loan(layout)?;
    let h = msg.header_mut();
    h.kind = kind as u32;
    h.frame_id = seq;
    h.sender_stage = StageId::Bench as u32;
    publisher.send(msg)?;
    Ok(())
}

/// Blocks on the subscriber's event service until a message arrives; validates it and
/// returns (kind, payload length, frame id).
fn recv_bytes(sub: &TensorSubscriber) -> anyhow::Result<(MsgKind, usize, u64)> {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(msg) = sub.receive()? {
            let view = msg.view()?;
            let len = view.u8(TensorName::Bytes, 0).map(|b| b.len()).unwrap_or(0);
            return Ok((view.kind, len, view.header.frame_id));
        }
        if Instant::now() > deadline {
            bail!("no reply on {} within {WAIT:?}", sub.channel);
        }
        sub.wait(WAIT)?;
    }
}

/// The echo child: replies to every ping with a message of the same size until `Done`;
/// then echoes the Unix socket until it closes.
pub fn run_echo(pipeline_id: &str, socket: &Path) -> anyhow::Result<()> {
    let node = IpcNode::new(pipeline_id, "ipc-echo")?;
    let ping = node.subscriber("bench/ping", &qos())?;
    let pong = node.publisher("bench/pong", &qos())?;
    send_bytes(&pong, 64, MsgKind::Data, 0)?; // "ready"
    let mut counted = 0;
    loop {
        let (kind, len, frame) = recv_bytes_forever(&ping, &node)?;
        match (kind, frame) {
            (MsgKind::Done, _) => break,
            (_, STREAM_ID) => counted += 1,
            (_, FLUSH_ID) => send_bytes(&pong, 64, MsgKind::Data, std::mem::take(&mut counted))?,
            _ => send_bytes(&pong, len, MsgKind::Data, 0)?,
        }
    }
    let mut stream =
        UnixStream::connect(socket).with_context(|| format!("connect {}", socket.display()))?;
    let mut buf = vec![0u8; SIZES[2]];
    loop {
        let mut len = [0u8; 8];
        if stream.read_exact(&mut len).is_err() {
            return Ok(());
        }
        let n = u64::from_le_bytes(len) as usize;
        if n > buf.len() {
            bail!("socket echo: {n} bytes asked, buffer {}", buf.len());
        }
        stream.read_exact(&mut buf[..n])?;
        stream.write_all(&buf[..n])?;
    }
}

fn recv_bytes_forever(
    sub: &TensorSubscriber,
    node: &IpcNode,
) -> anyhow::Result<(MsgKind, usize, u64)> {
    loop {
        if let Some(msg) = sub.receive()? {
            let view = msg.view()?;
            let len = view.u8(TensorName::Bytes, 0).map(|b| b.len()).unwrap_or(0);
            return Ok((view.kind, len, view.header.frame_id));
        }
        if node.stop_requested() {
            bail!("stopped");
        }
        sub.wait(Duration::from_millis(500))?;
    }
}

/// One row of the table: round-trip latency summaries in microseconds.
pub struct IpcRow {
    pub bytes: usize,
    pub iceoryx_us: Summary,
    /// A one-way stream of messages loaned and sent (written in place, so not copied).
    pub iceoryx_mb_per_s: f64,
    pub socket_us: Summary,
}

pub fn iterations(bytes: usize, base: usize) -> usize {
    if bytes >= 16 << 20 {
        (base / 10).max(20)
    } else {
        base
    }
}

/// Runs both transports for every size against an echo child started from `exe`.
pub fn run_bench(exe: &Path, iters: usize) -> anyhow::Result<Vec<IpcRow>> {
    let pipeline_id = format!("bench{}", std::process::id());
    let socket = std::env::temp_dir().join(format!("d3former-ipc-{pipeline_id}.sock"));
    let _ = std::fs::remove_file(&socket);
    let listener =
        UnixListener::bind(&socket).with_context(|| format!("bind {}", socket.display()))?;
    let result = (|| {
        let node = IpcNode::new(&pipeline_id, "ipc-bench")?;
        let ping = node.publisher("bench/ping", &qos())?;
        let pong = node.subscriber("bench/pong", &qos())?;
        let mut child = std::process::Command::new(exe)
            .args(["bench", "ipc-echo", "--pipeline", &pipeline_id, "--socket"])
            .arg(&socket)
            .spawn()
            .context("start the echo process")?;
        let rows = (|| {
            recv_bytes(&pong).context("echo process did not come up")?;
            let mut ice = Vec::new();
            for &bytes in &SIZES {
                let n = iterations(bytes, iters);
                let mut us = Vec::with_capacity(n);
                for i in 0..(n + 10) {
                    let t0 = Instant::now();
                    send_bytes(&ping, bytes, MsgKind::Data, i as u64)?;
                    recv_bytes(&pong)?;
                    if i >= 10 {
                        us.push(t0.elapsed().as_secs_f64() * 1e6);
                    }
                }
                let t0 = Instant::now();
                for _ in 0..n {
                    send_bytes(&ping, bytes, MsgKind::Data, STREAM_ID)?;
                }
                send_bytes(&ping, 64, MsgKind::Data, FLUSH_ID)?;
                let (_, _, count) = recv_bytes(&pong)?;
                let secs = t0.elapsed().as_secs_f64();
                if count != n as u64 {
                    bail!("the echo counted {count} of {n} streamed messages");
                }
                ice.push((Summary::of(&us), (n * bytes) as f64 / 1e6 / secs));
            }
            send_bytes(&ping, 64, MsgKind::Done, 0)?;
            let (mut stream, _) = listener.accept()?;
            let buf = vec![7u8; SIZES[2]];
            let mut back = vec![0u8; SIZES[2]];
            let mut rows = Vec::new();
            for (k, &bytes) in SIZES.iter().enumerate() {
                let n = iterations(bytes, iters);
                let mut us = Vec::with_capacity(n);
                for i in 0..(n + 10) {
                    let t0 = Instant::now();
                    stream.write_all(&(bytes as u64).to_le_bytes())?;
                    stream.write_all(&buf[..bytes])?;
                    stream.read_exact(&mut back[..bytes])?;
                    if i >= 10 {
                        us.push(t0.elapsed().as_secs_f64() * 1e6);
                    }
                }
                rows.push(IpcRow {
                    bytes,
                    iceoryx_us: ice[k].0.clone(),
                    iceoryx_mb_per_s: ice[k].1,
                    socket_us: Summary::of(&us),
                });
            }
            drop(stream);
            Ok::<_, anyhow::Error>(rows)
        })();
        let status = child.wait()?;
        let rows = rows?;
        if !status.success() {
            bail!("echo process exited with {status}");
        }
        Ok(rows)
    })();
    let _ = std::fs::remove_file(&socket);
    d3former_msg::remove_pipeline_files(&pipeline_id);
    result
}

/// The table `d3former bench ipc` prints.
pub fn format_table(rows: &[IpcRow]) -> String {
    let mut s = String::from(
        "round trip (two processes), microseconds\n\
         payload  | iceoryx2 + events p50 / p95 / p99 | unix socket copy p50 / p95 / p99\n",
    );
    for r in rows {
        let size = if r.bytes >= 1 << 20 {
            format!("{} MB", r.bytes >> 20)
        } else {
            format!("{} KB", r.bytes >> 10)
        };
        s.push_str(&format!(
            "{size:<8} | {:>9.1} / {:>9.1} / {:>9.1}     | {:>9.1} / {:>9.1} / {:>9.1}\n",
            r.iceoryx_us.p50,
            r.iceoryx_us.p95,
            r.iceoryx_us.p99,
            r.socket_us.p50,
            r.socket_us.p95,
            r.socket_us.p99
        ));
    }
    if let (Some(a), Some(b)) = (rows.first(), rows.last()) {
        s.push_str(&format!(
            "iceoryx2 p50 {} / {}: {:.2}x (goal <= 2x); unix socket: {:.1}x\n",
            b.bytes >> 20,
            a.bytes >> 10,
            b.iceoryx_us.p50 / a.iceoryx_us.p50,
            b.socket_us.p50 / a.socket_us.p50
        ));
    }
    s
}

/// The table `d3former bench ipc --link zenoh` prints: the Zenoh link beside local iceoryx2.
pub fn format_link_table(ipc: &[IpcRow], zenoh: &[super::link::LinkRow]) -> String {
    let mut s = String::from(
        "two processes; round trip p50 / p95 in microseconds, one-way stream in MB/s\n\
         payload  | iceoryx2 local rtt       stream | Zenoh TCP link rtt       stream | rtt ratio\n",
    );
    for (i, z) in ipc.iter().zip(zenoh) {
        let size = if i.bytes >= 1 << 20 {
            format!("{} MB", i.bytes >> 20)
        } else {
            format!("{} KB", i.bytes >> 10)
        };
        s.push_str(&format!(
            "{size:<8} | {:>8.1} / {:>8.1} {:>9.0} | {:>8.1} / {:>8.1} {:>9.0} | {:>6.1}x\n",
            i.iceoryx_us.p50,
            i.iceoryx_us.p95,
            i.iceoryx_mb_per_s,
            z.rtt_us.p50,
            z.rtt_us.p95,
            z.mb_per_s,
            z.rtt_us.p50 / i.iceoryx_us.p50
        ));
    }
    s
}
