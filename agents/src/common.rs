use std::collections::BTreeSet;
use std::time::Duration;

use anyhow::{Context, Result};
use decswarm_core::ids::Role;
use decswarm_mission::scenario::Scenario;
use decswarm_net::zenoh::Session;
use decswarm_net::zenoh::{handlers::FifoChannelHandler, pubsub::Subscriber, sample::Sample};
use decswarm_net::{Errors, LinkFilter};
use decswarm_proto::{decode, ConfigReply, Ctl, Keys};

#[derive(clap::Args, Clone, Debug)]
pub struct AgentArgs {
    /// This agent's index (uav and sensor; central ignores it).
    #[arg(long, default_value_t = 0)]
    pub id: usize,
    /// uav: fly this many UAVs, `id` to `id + count − 1`, in this process, on one session
    /// (`net.uavs_per_process`; `decswarm run` passes it).
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    #[command(flatten)]
    pub role: decswarm_net::RoleArgs,
}

pub struct Joined {
    pub session: Session,
    pub keys: Keys,
    pub reply: ConfigReply,
    pub sc: Scenario,
}

pub async fn start(args: &AgentArgs) -> Result<Joined> {
    let (session, keys, reply) = args.role.join().await?;
    let sc = Scenario::from_toml_str(&reply.scenario_toml).map_err(anyhow::Error::msg).context("scenario")?;
    Ok(Joined { session, keys, reply, sc })
}

/// How long an agent waits for its neighbours' messages of a tick before deciding
/// with what it has.
pub fn neighbour_wait(sc: &Scenario) -> Duration {
    use decswarm_mission::scenario::Clock;
    match sc.clock {
        // Just inside the world's own deadline: waiting shorter would make a slow tick
        // decide on partial information, which breaks lockstep determinism.
        Clock::Lockstep => Duration::from_secs_f64(0.9 * sc.step_deadline_ms / 1e3),
        Clock::Realtime => Duration::from_secs_f64(0.3 * sc.dt / sc.speed),
    }
}

/// Applies one `ctl` message: link faults go to the filter. Returns true on Stop.
pub fn handle_ctl(bytes: &[u8], links: &mut LinkFilter, errors: &mut Errors) -> bool {
    handle_ctl_killed(bytes, links, errors, &mut BTreeSet::new())
}

/// [`handle_ctl`], and the UAVs a scenario fault killed (`Ctl::FaultsApplied`, which the
/// orchestrator sends before the world starts the tick) go to `killed`: dead from that
/// tick on whether or not this process has seen their liveliness token end yet, so that
/// a lockstep run with kills decides alike every time.
pub fn handle_ctl_killed(
    bytes: &[u8],
    links: &mut LinkFilter,
    errors: &mut Errors,
    killed: &mut BTreeSet<usize>,
) -> bool {
    match decode::<Ctl>(bytes) {
        Ok(Ctl::FaultsApplied { killed: k, .. }) => {
            killed.extend(k.iter().filter(|a| a.role == Role::Uav).map(|a| a.index));
            false
        }
        Ok(Ctl::Stop) => true,
        Ok(Ctl::Link(cmd)) => {
            if links.apply(&cmd) {
                tracing::info!("link fault applied: {cmd:?}");
            }
            false
        }
        // A UAV takes its goal from its navigation, at the tick the world does.
        Ok(Ctl::Start | Ctl::Goals { .. }) => false,
        Err(e) => {
            errors.decode(&e);
            false
        }
    }
}

/// Applies every `ctl` message already received, without waiting. Returns true on Stop.
pub fn drain_ctl(ctl: &Subscriber<FifoChannelHandler<Sample>>, links: &mut LinkFilter, errors: &mut Errors) -> bool {
    while let Ok(Some(s)) = ctl.try_recv() {
        if handle_ctl(&s.payload().to_bytes(), links, errors) {
            return true;
        }
    }
    false
}
