//! One loop for every computing stage process: a [`Node`] says what it reads, computes and
//! sends; [`run`] receives, validates, decodes, computes, sends, and turns bad input into
//! error records, the same way for each of them.
//!
//! Two shapes of input, chosen by [`Node::JOIN`]:
//!
//! - **per message** (`JOIN = None`): every message on [`Node::INPUT`] is one item
//!   (`describe` / `backbone`: a cloud; `pose`: a pair's correspondences). Replica `r` of `n`
//!   takes the items whose [`Node::KEY`] id is `r` modulo `n`.
//! - **joined by pair** (`JOIN = Some(channel)`): a pair's message on [`Node::INPUT`] (the
//!   source's announcement, or FEDL's output) waits in a [`PairJoin`] until both of its
//!   clouds' per-cloud outputs are in on the `JOIN` channel; then the three are one item
//!   (`match`, `fedl`, `rkdl`).
//!
//! Whatever goes wrong with an item leaves one error record with the item's ids on
//! [`Node::OUTPUT`], and the loop goes on: a message that cannot be trusted (its ids and
//! layout failed validation) at once, an upstream error record passed on with its text, a
//! decode or compute error with its causes.

use d3former_msg::{MsgError, MsgHeader, MsgKind, MsgView, TensorPublisher};

use super::codec::{send_error, Envelope};
use super::pair_join::{send_or_error, PairJoin};
use super::stage_ctx::StageCtx;
use d3former_model::CloudFeatures;

/// Which id of a per-message item picks its replica.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    Cloud,
    Pair,
}

/// Both clouds' per-cloud outputs of a pair (joining nodes only).
pub struct Clouds<'a> {
    pub source: &'a CloudFeatures,
    pub target: &'a CloudFeatures,
}

/// What one stage process computes.
pub trait Node {
    /// The decoded message of [`Node::INPUT`].
    type Input;
    /// What the node publishes per item.
    type Output;
    /// The channel whose messages are the items (or the pairs' messages, when joining).
    const INPUT: &'static str;
    /// The per-cloud channel to join each pair's message with, if any.
    const JOIN: Option<&'static str>;
    /// Where the outputs and error records go.
    const OUTPUT: &'static str;
    /// Which id splits per-message items among replicas (joins always split by pair).
    const KEY: Key = Key::Pair;
    /// Append both clouds' timing trails to a joined pair's (not when the pair's message
    /// carries them already, as FEDL's output does).
    const MERGE_TRAILS: bool = true;

    /// The message's tensors as this node's input.
    fn decode(view: &MsgView<'_>) -> Result<Self::Input, MsgError>;
    /// The work; `clouds` is `Some` exactly when [`Node::JOIN`] is.
    fn process(
        &self,
        input: Self::Input,
        clouds: Option<Clouds<'_>>,
    ) -> anyhow::Result<Self::Output>;
    /// Publishes an output.
    fn send(
        out: &TensorPublisher,
        env: Envelope<'_>,
        output: &Self::Output,
    ) -> Result<(), MsgError>;
}

/// The stage process's loop: ports, readiness, then items until a stop request.
pub fn run<N: Node>(ctx: StageCtx, node: N) -> anyhow::Result<()> {
    let input = ctx.subscriber(N::INPUT)?;
    let join_input = N::JOIN.map(|ch| ctx.subscriber(ch)).transpose()?;
    let out = ctx.publisher(N::OUTPUT)?;
    ctx.ready()?;
    let mut join = PairJoin::<Result<N::Input, String>>::new(&ctx, N::MERGE_TRAILS);
    let mut inputs = vec![&input];
    inputs.extend(join_input.as_ref());
    while ctx.wait(&inputs)? {
        while let Some(msg) = input.receive()? {
            ctx.beat();
            let header = *msg.header();
            let key = match (N::JOIN, N::KEY) {
                (None, Key::Cloud) => header.cloud_id,
                _ => header.pair_id,
            };
            if !join.mine(key) {
                continue;
            }
            let input = match msg.view() {
                // Ids that cannot be trusted: an error record now, nothing waits for them.
                Err(e) => {
                    ctx.log(format!("bad input: {e}"));
                    send_error(
                        &out,
                        &header,
                        ctx.stage,
                        Some(ctx.pair_time()),
                        &e.to_string(),
                    )?;
                    continue;
                }
                Ok(view) if view.kind == MsgKind::Error => Err(view.error_text()),
                Ok(view) => N::decode(&view).map_err(|e| format!("{:#}", anyhow::Error::from(e))),
            };
            match &join_input {
                Some(_) => join.add_pair(header, input),
                None => finish(&ctx, &node, &out, &header, ctx.pair_time(), input, None)?,
            }
        }
        if let Some(clouds) = &join_input {
            join.receive_clouds(&ctx, clouds)?;
            join.run_ready(&ctx, &out, |header, input, s, t, time| {
                let clouds = Clouds {
                    source: s,
                    target: t,
                };
                finish(&ctx, &node, &out, header, time, input, Some(clouds))
            })?;
        }
    }
    Ok(())
}

/// One item's output, or its error record.
fn finish<N: Node>(
    ctx: &StageCtx,
    node: &N,
    out: &TensorPublisher,
    header: &MsgHeader,
    time: d3former_msg::StageTime,
    input: Result<N::Input, String>,
    clouds: Option<Clouds<'_>>,
) -> anyhow::Result<()> {
    let result = input
        .map_err(anyhow::Error::msg)
        .and_then(|input| node.process(input, clouds));
    send_or_error(ctx, out, header, time, result, N::send)
}

/// A joining node's clouds (always there for a node with [`Node::JOIN`]).
pub fn joined(clouds: Option<Clouds<'_>>) -> anyhow::Result<Clouds<'_>> {
    clouds.ok_or_else(|| anyhow::anyhow!("a joining stage was handed no clouds"))
}
