//! Who is alive, from liveliness tokens: a Put is a join, a Delete a death.

use std::collections::BTreeSet;

use anyhow::Result;
use decswarm_core::ids::Role;
use decswarm_proto::Keys;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

use crate::zenoh;

/// The liveliness channel's capacity: every token of the largest run (1000 UAVs, sensors,
/// the world and the centre) and its deaths. zenoh's default of 256 blocks zenoh's receive
/// thread once full, and an agent drains its channel only after it declared its own token:
/// with more than 256 agents already up, a late agent's zenoh thread stalled on the full
/// channel before its token went out, and the run never saw it join.
pub const TOKENS: usize = 8192;

pub struct Liveness {
    keys: Keys,
    sub: Subscriber<FifoChannelHandler<Sample>>,
    pub uavs: BTreeSet<usize>,
    pub sensors: BTreeSet<usize>,
    dead_uavs: BTreeSet<usize>,
    dead_sensors: BTreeSet<usize>,
    world_seen: bool,
    world_gone: bool,
    central_dead: bool,
}

impl Liveness {
    pub async fn new(session: &Session, keys: &Keys) -> Result<Self> {
        let sub = session
            .liveliness()
            .declare_subscriber(keys.alive_all())
            .history(true)
            .with(FifoChannel::new(TOKENS))
            .await
            .map_err(anyhow::Error::msg)?;
        Ok(Liveness {
            keys: keys.clone(),
            sub,
            uavs: BTreeSet::new(),
            sensors: BTreeSet::new(),
            dead_uavs: BTreeSet::new(),
            dead_sensors: BTreeSet::new(),
            world_seen: false,
            world_gone: false,
            central_dead: false,
        })
    }

    /// Whether UAV `id` counts as live. The orchestrator starts tick 0 only when every
    /// token is up, so an agent is live until its token's Delete is seen, whether or not
    /// this process's own liveliness history has caught up yet. That keeps the set of
    /// agents a lockstep tick waits for independent of message timing.
    pub fn uav_live(&self, id: usize) -> bool {
        !self.dead_uavs.contains(&id)
    }

    /// The UAVs whose token's Delete was seen.
    pub fn dead_uavs(&self) -> &BTreeSet<usize> {
        &self.dead_uavs
    }

    /// Whether the command centre counts as live: until its token's Delete is seen, as
    /// for the UAVs.
    pub fn central_live(&self) -> bool {
        !self.central_dead
    }

    pub fn sensor_live(&self, id: usize) -> bool {
        !self.dead_sensors.contains(&id)
    }

    /// Whether the world's token went away after it was seen: the run is over, or this
    /// process is cut off from it (a remote agent then exits rather than wait forever).
    pub fn world_gone(&self) -> bool {
        self.world_gone
    }

    /// Waits for the next liveliness change and applies it.
    pub async fn next(&mut self) {
        match self.sub.recv_async().await {
            Ok(s) => self.apply(&s),
            Err(_) => std::future::pending().await,
        }
    }

    /// Applies whatever changes are already queued, without waiting.
    pub fn drain(&mut self) {
        while let Ok(Some(s)) = self.sub.try_recv() {
            self.apply(&s);
        }
    }

    fn apply(&mut self, s: &Sample) {
        let Some(who) = self.keys.parse_alive(s.key_expr().as_str()) else { return };
        let id = who.index;
        let (set, dead) = match who.role {
            Role::Uav => (&mut self.uavs, &mut self.dead_uavs),
            Role::Sensor => (&mut self.sensors, &mut self.dead_sensors),
            Role::World => {
                match s.kind() {
                    SampleKind::Put => self.world_seen = true,
                    SampleKind::Delete => self.world_gone = self.world_seen,
                }
                return;
            }
            Role::Central => {
                match s.kind() {
                    SampleKind::Put => self.central_dead = false,
                    SampleKind::Delete => self.central_dead = true,
                }
                return;
            }
        };
        match s.kind() {
            SampleKind::Put => {
                set.insert(id);
                dead.remove(&id);
            }
            SampleKind::Delete => {
                if set.remove(&id) {
                    dead.insert(id);
                }
            }
        }
    }
}
