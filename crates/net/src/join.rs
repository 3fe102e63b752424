//! Joining a run: open a session, fetch the resolved scenario from the orchestrator's
//! `config` queryable, and helpers every role shares.

use std::time::{Duration, Instant};

use decswarm_proto::{decode, encode, ConfigReply, Keys};
use zenoh::Session;

use crate::{config, open, ConnectArgs, NetError};

/// Opens a client session, retrying every 250 ms until `timeout`: the router may not be
/// up yet (an agent on another host started first), or busy with hundreds of others.
pub async fn open_client(args: &ConnectArgs, timeout: Duration) -> Result<Session, NetError> {
    let start = Instant::now();
    loop {
        match open(config(args, "client")?).await {
            Ok(s) => return Ok(s),
            Err(e) if start.elapsed() >= timeout => return Err(e),
            Err(e) => {
                tracing::debug!("{e}; retrying");
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        }
    }
}

/// Opens a client session and fetches the run's configuration, retrying until `timeout`.
pub async fn join(
    args: &ConnectArgs,
    run_id: &str,
    timeout: Duration,
) -> Result<(Session, Keys, ConfigReply), NetError> {
    let start = Instant::now();
    let session = open_client(args, timeout).await?;
    let keys = Keys::new(run_id);
    let mut refused = None;
    loop {
        if let Ok(replies) = session.get(keys.config()).timeout(Duration::from_millis(500)).await {
            while let Ok(reply) = replies.recv_async().await {
                let Ok(sample) = reply.result() else { continue };
                let Ok(c) = decode::<ConfigReply>(&sample.payload().to_bytes()) else { continue };
                // An incoherent reply is refused; a coherent one (the orchestrator's) may follow.
                match coherent(&c) {
                    Ok(()) => return Ok((session, keys, c)),
                    Err(e) => refused = Some(e),
                }
            }
        }
        if start.elapsed() > timeout {
            return Err(match refused {
                Some(e) => NetError::Refused(format!("run {run_id}'s configuration was refused: {e}")),
                None => NetError::Open(format!("no configuration for run {run_id} within {timeout:?}")),
            });
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A configuration reply that parses and fits its scenario.
fn coherent(c: &ConfigReply) -> Result<(), String> {
    let sc = decswarm_core::scenario::Scenario::from_toml_str(&c.scenario_toml)?;
    c.check(&sc)
}

/// Publishes one message on a key.
pub async fn put<T: serde::Serialize>(session: &Session, key: &str, msg: &T) {
    if let Err(e) = session.put(key, encode(msg)).await {
        tracing::warn!("put {key}: {e}");
    }
}

/// A declared publisher: its key expression is declared once, so every message after that
/// travels with a numeric key id instead of a string the router has to match again.
pub async fn publisher(session: &Session, key: String) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    session.declare_publisher(key).await.map_err(anyhow::Error::msg)
}

/// Publishes one message on a declared publisher.
pub async fn send<T: serde::Serialize>(p: &zenoh::pubsub::Publisher<'_>, msg: &T) {
    if let Err(e) = p.put(encode(msg)).await {
        tracing::warn!("put {}: {e}", p.key_expr());
    }
}

/// Publishes one message on a declared publisher without awaiting: for zenoh's receive
/// callbacks, which are not async.
pub fn send_now<T: serde::Serialize>(p: &zenoh::pubsub::Publisher<'_>, msg: &T) {
    use zenoh::Wait;
    if let Err(e) = p.put(encode(msg)).wait() {
        tracing::warn!("put {}: {e}", p.key_expr());
    }
}
