//! `decswarm run SCENARIO --foxglove [ADDR]`: the run's channels served live over the
//! Foxglove WebSocket protocol (the `foxglove` crate's server, on loopback behind
//! [`super::handshake`], so that viewers offering `foxglove.sdk.v1` and those offering
//! only `foxglove.websocket.v1` are both served), so that a Foxglove viewer connected to
//! `ws://ADDR` watches the swarm fly. The channels and their messages are those of `decswarm export` (see export.rs),
//! built from the rows the orchestrator writes as it writes them, and stamped `tick × dt`.
//! Without `--foxglove` none of this exists: the orchestrator holds no `Live`.

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::{Context as _, Result};
use decswarm_mission::scenario::Scenario;
use decswarm_proto::{Event, MissionTick, SensorTick};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use serde_json::{json, Value};

use super::outputs::TickReport;
use crate::cmd::export::{at, log_msg, metrics_msg, scene, schema_of, sensor_msg, target_msg, uav_msg, TRAIL};

/// The default address of `--foxglove` with no value: the Foxglove app's default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// The messages queued for one client before the server drops its newest (ours).
pub const BACKLOG: usize = 128;

/// The live server of one run and its channels.
pub struct Live {
    server: Option<WebSocketServerHandle>,
    ctx: Arc<Context>,
    channels: HashMap<String, Arc<RawChannel>>,
    dt: f64,
    sensors: Vec<[f64; 2]>,
    edges: Vec<(usize, usize)>,
    /// The obstacles' outlines, drawn in every scene.
    obstacles: Vec<Vec<[f64; 2]>>,
    /// A 3D run: the UAV messages carry z, the climb rate and the goal's altitude.
    three_d: bool,
    trails: BTreeMap<u64, Vec<[f64; 2]>>,
    metrics_header: Arc<Vec<String>>,
    /// Where it listens (the port chosen, when ADDR's port is 0).
    pub addr: SocketAddr,
}

impl Live {
    /// Starts the server on `addr`, on this runtime.
    pub async fn start(addr: SocketAddr, sc: &Scenario, edges: &[(u32, u32)], metrics_header: &str) -> Result<Live> {
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name(format!("decswarm {}", sc.name))
            .bind("127.0.0.1", 0)
            // Each client's queue: past this many messages a slow client's are dropped
            // (the crate's default is 1024; a run's scene can be tens of KB).
            .message_backlog_size(BACKLOG)
            .context(&ctx)
            .start()
            .await
            .context("cannot start the Foxglove server on loopback")?;
        let inner = SocketAddr::new([127, 0, 0, 1].into(), server.port());
        let addr = super::handshake::front(addr, inner).await?;
        Ok(Live {
            server: Some(server),
            ctx,
            channels: HashMap::new(),
            dt: sc.dt,
            sensors: sc.sensor_positions(),
            edges: edges.iter().map(|&(a, b)| (a as usize, b as usize)).collect(),
            obstacles: crate::cmd::export::obstacle_outlines(sc),
            three_d: sc.flight().is_some_and(|f| f.mission.three_d()),
            trails: BTreeMap::new(),
            metrics_header: Arc::new(metrics_header.split(',').map(str::to_string).collect()),
            addr,
        })
    }

    /// The channel of `topic`, advertised the first time it is asked for.
    fn channel(&mut self, topic: &str) -> Option<Arc<RawChannel>> {
        if let Some(ch) = self.channels.get(topic) {
            return Some(ch.clone());
        }
        let (name, schema) = schema_of(topic);
        let built = ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(name, "jsonschema", schema.to_string().into_bytes()))
            .context(&self.ctx)
            .build_raw();
        match built {
            Ok(ch) => {
                self.channels.insert(topic.to_string(), ch.clone());
                Some(ch)
            }
            Err(e) => {
                tracing::warn!("foxglove channel {topic}: {e}");
                None
            }
        }
    }

    /// Logs the message `make` builds on `topic` at `ns`; a channel that no client
    /// subscribes to costs no message at all.
    fn log(&mut self, topic: &str, ns: u64, make: impl FnOnce() -> Value) {
        if let Some(ch) = self.channel(topic).filter(|ch| ch.has_sinks()) {
            send(&ch, ns, &make());
        }
    }

    /// One tick's state, estimate and scene messages.
    pub fn tick(&mut self, r: &TickReport) {
        let (k, ns) = (r.tick, at(r.tick, self.dt));
        let t = json!(k as f64 * self.dt);
        let scene_on = self.channel("/scene").is_some_and(|ch| ch.has_sinks());
        let mut uavs: Vec<Value> = vec![];
        let (mut goals, mut targets) = (vec![], vec![]);
        let mut estimates: BTreeMap<u64, Vec<(u64, [f64; 2])>> = BTreeMap::new();
        let mut truth_at = None;
        let rows = match r.mission {
            MissionTick::Uavs(u) => (&u.uavs[..], &u.targets[..]),
            MissionTick::Sensors(SensorTick { truth, sensors, .. }) => {
                for s in sensors {
                    let make = || sensor_msg(k, &json!(s.x_hat), &json!(s.p), &json!(s.z), &json!(truth));
                    self.log(&format!("/sensor/{}/estimate", s.id), ns, make);
                    if s.x_hat.len() >= 2 {
                        estimates.entry(k).or_default().push((s.id as u64, [s.x_hat[0], s.x_hat[1]]));
                    }
                }
                if truth.len() >= 2 {
                    truth_at = Some([truth[0], truth[1]]);
                }
                (&[][..], &[][..])
            }
        };
        for u in rows.0 {
            let ([x, y, v, h, z], [f, phi, climb], [gx, gy, gz]) = (u.state, u.control, u.goal);
            let nbrs: Vec<u64> = u.neighbours.iter().map(|&j| j as u64).collect();
            let three_d = self.three_d;
            let make = || {
                let mut m = uav_msg(k, u.id as u64, t.clone(), [x, y, v, h, f, phi, gx, gy].map(|a| json!(a)), &nbrs);
                if three_d {
                    (m["z"], m["climb"], m["goal_z"]) = (json!(z), json!(climb), json!(gz));
                }
                m
            };
            let topic = format!("/uav/{}/state", u.id);
            if scene_on {
                // Built once for the scene and the channel both.
                let m = make();
                if let Some(ch) = self.channel(&topic).filter(|ch| ch.has_sinks()) {
                    send(&ch, ns, &m);
                }
                uavs.push(m);
            } else {
                self.log(&topic, ns, make);
            }
            goals.push([gx, gy, gz]);
            let tr = self.trails.entry(u.id as u64).or_default();
            tr.push([x, y]);
            if tr.len() > TRAIL {
                tr.remove(0);
            }
        }
        for g in rows.1 {
            let make = || target_msg(k, t.clone(), [g.pos[0], g.pos[1], g.speed, g.heading].map(|a| json!(a)));
            self.log(&format!("/target/{}/state", g.id), ns, make);
            targets.push(g.pos);
        }
        if !scene_on {
            return;
        }
        let goals = (!goals.is_empty()).then_some(&goals);
        let targets = (!targets.is_empty()).then_some(&targets);
        let s = scene(
            k,
            self.dt,
            &uavs,
            goals,
            targets,
            &self.sensors,
            &self.edges,
            &self.obstacles,
            &estimates,
            truth_at.as_ref(),
            &self.trails,
        );
        self.log("/scene", ns, || s);
    }

    /// One metrics.csv row, as written.
    pub fn metrics(&mut self, k: u64, line: &str) {
        let cells: Vec<&str> = line.split(',').collect();
        let header = self.metrics_header.clone();
        self.log("/metrics", at(k, self.dt), || metrics_msg(&header, &cells));
    }

    /// One events.jsonl line `line`, as written, of the event `ev`.
    pub fn event(&mut self, ev: &Event, line: &str) {
        let ns = ev.tick().map_or(0, |k| at(k, self.dt));
        self.log("/events", ns, || log_msg(ns, ev, line));
    }
}

/// One message on a channel, stamped `ns`.
/// The warning for a live view that listens beyond loopback, where anyone who can reach
/// it watches the run without credentials.
pub fn exposed(addr: SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!("the live view listens on {addr} beyond loopback: anyone who can reach it watches the run, without credentials")
    })
}

fn send(ch: &RawChannel, ns: u64, v: &Value) {
    ch.log_with_meta(v.to_string().as_bytes(), PartialMetadata { log_time: Some(ns) });
}

impl Drop for Live {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            // The clients are told the server is going; nothing waits for them.
            drop(s.stop());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_view_beyond_loopback_is_warned_of() {
        for a in ["0.0.0.0:8765", "[::]:8765", "10.0.0.1:8765"] {
            let w = exposed(a.parse().unwrap()).unwrap_or_else(|| panic!("{a}"));
            assert!(w.contains(a) && w.contains("without credentials"), "{w}");
        }
        for a in ["127.0.0.1:8765", "127.0.0.2:0", "[::1]:8765"] {
            assert_eq!(exposed(a.parse().unwrap()), None, "{a}");
        }
    }
}
