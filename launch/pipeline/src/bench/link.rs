//! `bench ipc --link zenoh`: the Zenoh link between hosts beside local iceoryx2, both
//! between two processes: round-trip latency, and throughput of a one-way stream (the
//! receiver counts, then acknowledges once).
//!
//! The Zenoh side moves bytes as a pipeline link does: one copy out of the sender's buffer
//! into the put, TCP (here over loopback, so the network itself costs nothing; a real link
//! adds its own round trip and bandwidth), one copy out of the received payload.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use zenoh::handlers::FifoChannel;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use super::ipc::{iterations, SIZES};
use crate::link::{open_session, Endpoints};
use crate::stats::Summary;

const WAIT: Duration = Duration::from_secs(10);
/// Frame tags: echo this back; count it; reply with the count; end.
const ECHO: u8 = b'E';
const STREAM: u8 = b'S';
const FLUSH: u8 = b'F';
const QUIT: u8 = b'Q';

/// One row: Zenoh round trip and stream throughput for a payload size.
pub struct LinkRow {
    pub bytes: usize,
    pub rtt_us: Summary,
    pub mb_per_s: f64,
}

fn keys(id: &str) -> (String, String, String) {
    (
        format!("d3former/bench/{id}/ping"),
        format!("d3former/bench/{id}/pong"),
        format!("d3former/bench/{id}/echo"),
    )
}

/// The echo child: answers `ECHO` frames with the same bytes, counts `STREAM` frames and
/// answers `FLUSH` with the count, ends on `QUIT`.
pub fn run_echo(id: &str, connect: &str) -> anyhow::Result<()> {
    let session = open_session(&Endpoints {
        listen: Vec::new(),
        connect: vec![connect.to_string()],
    })?;
    let (ping, pong, echo) = keys(id);
    let sub = session
        .declare_subscriber(ping)
        .with(FifoChannel::new(16))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    let publisher = session
        .declare_publisher(pong)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("publisher: {e}"))?;
    let _token = session
        .liveliness()
        .declare_token(echo)
        .wait()
        .map_err(|e| anyhow::anyhow!("token: {e}"))?;
    let mut counted = 0u64;
    loop {
        let Some(sample) = sub
            .recv_timeout(Duration::from_secs(60))
            .map_err(|e| anyhow::anyhow!("receive: {e}"))?
        else {
            bail!("no frame for 60 s");
        };
        // One copy out, as a link-in does into shared memory.
        let bytes = sample.payload().to_bytes().into_owned();
        match bytes.first() {
            Some(&ECHO) => publisher.put(bytes).wait(),
            Some(&STREAM) => {
                counted += 1;
                Ok(())
            }
            Some(&FLUSH) => {
                let n = std::mem::take(&mut counted);
                publisher.put(n.to_le_bytes().to_vec()).wait()
            }
            Some(&QUIT) => return Ok(()),
            _ => bail!("unknown frame of {} bytes", bytes.len()),
        }
        .map_err(|e| anyhow::anyhow!("reply: {e}"))?;
    }
}

/// A free TCP port on loopback (bound, then released for Zenoh to take).
fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("find a free port")?;
    Ok(l.local_addr()?.port())
}

/// Runs the Zenoh side for every size against an echo child started from `exe`.
pub fn run_bench(exe: &std::path::Path, iters: usize) -> anyhow::Result<Vec<LinkRow>> {
    let id = format!("b{}", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let session = open_session(&Endpoints {
        listen: vec![endpoint.clone()],
        connect: Vec::new(),
    })?;
    let (ping, pong, echo) = keys(&id);
    let publisher = session
        .declare_publisher(ping)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("publisher: {e}"))?;
    let sub = session
        .declare_subscriber(pong)
        .with(FifoChannel::new(16))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    let mut child = std::process::Command::new(exe)
        .args(["bench", "link-echo", "--id", &id, "--connect", &endpoint])
        .spawn()
        .context("start the echo process")?;
    let rows = (|| {
        let deadline = Instant::now() + WAIT;
        loop {
            let up = session
                .liveliness()
                .get(&echo)
                .timeout(Duration::from_secs(1))
                .wait()
                .map_err(|e| anyhow::anyhow!("liveliness: {e}"))?
                .recv()
                .is_ok();
            if up {
                break;
            }
            if Instant::now() > deadline {
                bail!("the echo process did not come up within {WAIT:?}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // The subscriber's declaration reaches the publisher shortly after the token.
        std::thread::sleep(Duration::from_millis(200));
        let recv = || -> anyhow::Result<Vec<u8>> {
            match sub.recv_timeout(WAIT) {
                Ok(Some(s)) => Ok(s.payload().to_bytes().into_owned()),
                Ok(None) => bail!("no reply within {WAIT:?}"),
                Err(e) => bail!("receive: {e}"),
            }
        };
        let mut rows = Vec::new();
        for &bytes in &SIZES {
            let mut buf = vec![7u8; bytes];
            let n = iterations(bytes, iters);
            let mut us = Vec::with_capacity(n);
            buf[0] = ECHO;
            for i in 0..(n + 10) {
                let t0 = Instant::now();
                publisher
                    .put(buf.clone())
                    .wait()
                    .map_err(|e| anyhow::anyhow!("put: {e}"))?;
                let back = recv()?;
                if back.len() != bytes {
                    bail!("echo of {} bytes for {bytes}", back.len());
                }
                if i >= 10 {
                    us.push(t0.elapsed().as_secs_f64() * 1e6);
                }
            }
            buf[0] = STREAM;
            let t0 = Instant::now();
            for _ in 0..n {
                publisher
                    .put(buf.clone())
                    .wait()
                    .map_err(|e| anyhow::anyhow!("put: {e}"))?;
            }
            publisher
                .put(vec![FLUSH])
                .wait()
                .map_err(|e| anyhow::anyhow!("put: {e}"))?;
            let count = u64::from_le_bytes(recv()?.as_slice().try_into().context("count")?);
            let secs = t0.elapsed().as_secs_f64();
            if count != n as u64 {
                bail!("the echo counted {count} of {n} streamed frames");
            }
            rows.push(LinkRow {
                bytes,
                rtt_us: Summary::of(&us),
                mb_per_s: (n * bytes) as f64 / 1e6 / secs,
            });
        }
        publisher
            .put(vec![QUIT])
            .wait()
            .map_err(|e| anyhow::anyhow!("put: {e}"))?;
        Ok(rows)
    })();
    let status = child.wait()?;
    let rows = rows?;
    if !status.success() {
        bail!("echo process exited with {status}");
    }
    Ok(rows)
}
