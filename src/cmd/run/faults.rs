//! Applying a fault: a signal to an agent's process group, or a link command on `ctl` for
//! every receiver to enforce.

use decswarm_core::ids::{AgentId, FaultKind};
use decswarm_net::zenoh::Session;
use decswarm_proto::{encode, Ctl, InjectRequest, Keys, LinkCmd};
use serde_json::json;

use super::children::Children;

/// Applies one fault (already checked against the scenario). Returns the agents it
/// killed, whose deaths are then awaited: the target, and the UAVs that fly in its process
/// (`net.uavs_per_process`).
pub async fn apply(
    f: &InjectRequest,
    children: &mut Children,
    session: &Session,
    keys: &Keys,
) -> Result<Vec<AgentId>, String> {
    let sig = match f.kind {
        FaultKind::Kill => libc::SIGKILL,
        FaultKind::Pause => libc::SIGSTOP,
        FaultKind::Resume => libc::SIGCONT,
        FaultKind::LinkDown | FaultKind::LinkUp | FaultKind::Loss | FaultKind::Delay => {
            let cmd = LinkCmd::of(f).ok_or_else(|| format!("a {} fault needs a link", f.kind))?;
            session.put(keys.ctl(), encode(&Ctl::Link(cmd))).await.map_err(|e| format!("cannot publish: {e}"))?;
            return Ok(vec![]);
        }
    };
    let target = f.target.ok_or_else(|| format!("a {} fault needs a target", f.kind))?;
    children.signal_one(target, sig)?;
    Ok(if f.kind == FaultKind::Kill { children.hosted_with(target) } else { vec![] })
}

/// The `events.jsonl` line of a fault, before its outcome is added.
pub fn event(f: &InjectRequest, source: &str, tick: u64, wall_s: f64) -> serde_json::Value {
    let mut ev = json!({"event": "fault", "kind": f.kind, "source": source, "tick": tick, "wall_s": wall_s});
    if let Some(t) = &f.target {
        ev["target"] = json!(t);
    }
    if let Some([a, b]) = &f.link {
        ev["link"] = json!([a, b]);
    }
    if let Some(p) = f.p {
        ev["p"] = json!(p);
    }
    if let Some(ms) = f.ms {
        ev["ms"] = json!(ms);
    }
    ev
}
