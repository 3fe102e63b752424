//! Closed runs: per-run credentials and zenoh's own access control.
//!
//! A run writes its access directory, `RUN_DIR/access/`, before its router opens:
//!
//! - `users.txt`: one `user:password` line per user, the router's user/password dictionary,
//!   written last (each file is written whole, by a rename), so its presence means the rest
//!   is there;
//! - `<agent>.json5` (`uav-3.json5`, `world-0.json5`, …), `inject.json5` and `bridge.json5`:
//!   a zenoh client configuration holding that user's credentials, and nothing else;
//! - `run-router.json5`: the run's own router: its zenoh id, and `access_control` with
//!   `default_permission: "deny"` and one policy per user;
//! - `router.json5`: the same rules for a host router (`decswarm router --access
//!   RUN_DIR/access`) that logs in to the run's router as the `router` user, whose
//!   credentials it holds. It trusts its upstream, the run's router, by that router's
//!   zenoh id: usrpwd authenticates only the side that connects, so the upstream link
//!   carries no user name. A zenoh id is a claim, not a proof; zenoh refuses a second
//!   session with the id of one that is up, but a user of the host router that claims it
//!   while the upstream link is down would get the upstream's rights there. Mutual TLS
//!   with `cert_common_names` subjects would close that; until then, agents that connect
//!   straight to the run's router are bound by their rules whatever they claim.
//!
//! Every file is mode 0600, the directory 0700. Passwords are 128 random bits. The run
//! removes the directory when it ends.
//!
//! What each user may do, under `swarm/<run>/` (`R`); ingress is what the user sends, egress
//! what the router passes to it:
//!
//! | user | puts | subscribes to (and receives) |
//! |---|---|---|
//! | `uav-i` | `uav/i/state`, `uav/i/control` | `uav/i/nav`, `uav/*/state`, `central/plan` |
//! | `uavs-a-b` (a process flying UAVs a to b, `net.uavs_per_process`) | what `uav-a` … `uav-b` may, together | |
//! | `sensor-i` | `sensor/i/estimate`, `sensor/i/ack` | `sensor/i/meas` (every sensor's under the centralized bound, which hears all), `sensor/*/estimate` |
//! | `central-0` | `central/plan` | `uav/*/state` |
//! | `world-0` | `uav/*/nav`, `sensor/*/meas`, `metrics/world/0` | `uav/*/control`, `sensor/*/ack`, `central/plan` (it scores the fusion centre's filters) |
//! | every agent | `metrics/<role>/<i>/errors`, token `alive/<role>/<i>` | `ctl`, `config` (query), tokens `alive/**` |
//! | `inject` | (queries `ctl/inject` only) | its replies |
//! | `bridge` (`decswarm bridge`) | nothing (queries `config`, and `ctl/goals` when the run takes goal inputs; holds no token); and what `uav-i` may, for each UAV i it flies (`--bridge-flies`) | `metrics/world/0`, `config` and `ctl/goals` replies, tokens `alive/**`; and what `uav-i` receives |
//! | `router` | everything under `R` (a host router, which enforces these rules on its own clients) | |
//!
//! The orchestrator is the embedded router's own session, which zenoh does not filter:
//! only it puts `ctl` and answers `config` and `ctl/inject`. Declarations (which keys have
//! subscribers and queryables) pass to every agent, as they carry no data.

use std::io::{Read, Write};
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use decswarm_core::ids::{AgentId, Role};
use decswarm_proto::Keys;
use serde_json::{json, Value};

use crate::NetError;

/// The `decswarm inject` user: it may only query `ctl/inject`.
pub const INJECT: &str = "inject";
/// A host router's user: it may do anything under the run's root.
pub const ROUTER: &str = "router";
/// The `decswarm bridge` user: it may read the world's reports and put nothing.
pub const BRIDGE: &str = "bridge";

/// Who a set of credentials belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum User {
    Agent(AgentId),
    /// One process flying the UAVs `first` … `first + count − 1`.
    Uavs {
        first: usize,
        count: usize,
    },
    Inject,
    Router,
    Bridge,
}

impl User {
    /// The user of a process that flies `agents`: the agent's own for one, a UAV host's for
    /// several (consecutive UAVs, as `decswarm run` groups them).
    pub fn of_process(agents: &[AgentId]) -> User {
        match agents {
            [a] => User::Agent(*a),
            _ => User::Uavs { first: agents.first().map_or(0, |a| a.index), count: agents.len() },
        }
    }

    pub fn name(self) -> String {
        match self {
            User::Agent(a) => a.to_string(),
            User::Uavs { first, count } => format!("uavs-{first}-{}", first + count.max(1) - 1),
            User::Inject => INJECT.into(),
            User::Router => ROUTER.into(),
            User::Bridge => BRIDGE.into(),
        }
    }
}

/// One permission: a message kind in one direction, on some key expressions.
struct Grant {
    flow: &'static str,
    message: &'static str,
    keys: Vec<String>,
}

fn grant(flow: &'static str, message: &'static str, keys: &[String]) -> Grant {
    Grant { flow, message, keys: keys.to_vec() }
}

/// What a run's roles may do beyond the usual: the centralized fusion bound, whose every
/// sensor hears every measurement; the bridge's goal input (`decswarm run --goals-input`);
/// and the UAVs the bridge flies (`decswarm run --bridge-flies`), whose rights it holds.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Reads {
    pub sensors_hear_all: bool,
    pub goals_input: bool,
    pub bridge_flies: Vec<usize>,
}

impl Reads {
    pub fn of(sc: &decswarm_mission::scenario::Scenario, goals_input: bool, bridge_flies: Vec<usize>) -> Self {
        Reads { sensors_hear_all: sc.sensors_hear_all(), goals_input, bridge_flies }
    }
}

/// What a user may send (ingress) and receive (egress). See the module's table.
fn grants(user: User, k: &Keys, reads: &Reads) -> Vec<Grant> {
    const IN: &str = "ingress";
    const OUT: &str = "egress";
    let all = k.all();
    let agent = match user {
        User::Router => {
            let messages = [
                "put",
                "delete",
                "declare_subscriber",
                "query",
                "declare_queryable",
                "reply",
                "liveliness_token",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ];
            return [IN, OUT]
                .into_iter()
                .flat_map(|f| messages.into_iter().map(move |m| (f, m)))
                .map(|(f, m)| grant(f, m, std::slice::from_ref(&all)))
                .collect();
        }
        User::Inject => {
            let inject = [k.inject()];
            return vec![
                grant(IN, "query", &inject),
                grant(OUT, "reply", &inject),
                grant(OUT, "declare_queryable", &inject),
            ];
        }
        User::Bridge => {
            let (reports, alive) = ([k.world_report()], [k.alive_all()]);
            let goals = reads.goals_input.then(|| {
                let g = [k.goals_input()];
                [grant(IN, "query", &g), grant(OUT, "reply", &g)]
            });
            let flown = reads.bridge_flies.iter().flat_map(|&i| grants(User::Agent(AgentId::uav(i)), k, reads));
            return [
                grant(IN, "declare_subscriber", &reports),
                grant(IN, "query", &[k.config()]),
                grant(IN, "declare_liveliness_subscriber", &alive),
                grant(IN, "liveliness_query", &alive),
                grant(OUT, "put", &reports),
                grant(OUT, "reply", &[k.config()]),
                grant(OUT, "liveliness_token", &alive),
                grant(OUT, "declare_subscriber", std::slice::from_ref(&all)),
                grant(OUT, "declare_queryable", std::slice::from_ref(&all)),
            ]
            .into_iter()
            .chain(goals.into_iter().flatten())
            .chain(flown)
            .collect();
        }
        User::Uavs { first, count } => {
            return (first..first + count).flat_map(|i| grants(User::Agent(AgentId::uav(i)), k, reads)).collect();
        }
        User::Agent(a) => a,
    };
    let i = agent.index;
    // (puts, subscriptions) of the role.
    let (puts, reads): (Vec<String>, Vec<String>) = match agent.role {
        Role::Uav => (vec![k.state(i), k.control(i)], vec![k.nav(i), k.state_all(), k.plan()]),
        Role::Sensor => {
            let meas = if reads.sensors_hear_all { k.meas_all() } else { k.meas(i) };
            (vec![k.estimate(i), k.ack(i)], vec![meas, k.estimate_all()])
        }
        Role::Central => (vec![k.plan()], vec![k.state_all()]),
        Role::World => {
            (vec![k.nav_all(), k.meas_all(), k.world_report()], vec![k.control_all(), k.ack_all(), k.plan()])
        }
    };
    let mut puts = puts;
    puts.push(k.errors(agent));
    let mut subs = reads.clone();
    subs.push(k.ctl());
    let mut received = reads;
    received.push(k.ctl());
    let alive = [k.alive_all()];
    vec![
        grant(IN, "put", &puts),
        grant(IN, "declare_subscriber", &subs),
        grant(IN, "liveliness_token", &[k.alive(agent)]),
        grant(IN, "declare_liveliness_subscriber", &alive),
        grant(IN, "liveliness_query", &alive),
        grant(IN, "query", &[k.config()]),
        grant(OUT, "put", &received),
        grant(OUT, "reply", &[k.config()]),
        grant(OUT, "liveliness_token", &alive),
        grant(OUT, "declare_subscriber", std::slice::from_ref(&all)),
        grant(OUT, "declare_queryable", std::slice::from_ref(&all)),
    ]
}

/// The `access_control` section for these users: default deny, one subject (by username)
/// and one policy per user; with `upstream`, also a subject of that zenoh id with the
/// `router` user's rights, the same rules (a host router's link to the run's router; so
/// `users` holds `router`, as [`users`] makes them).
pub fn access_control(users: &[User], keys: &Keys, reads: &Reads, upstream: Option<&str>) -> Value {
    let (mut rules, mut subjects, mut policies) = (vec![], vec![], vec![]);
    for &u in users {
        let name = u.name();
        let mut ids = vec![];
        for (j, g) in grants(u, keys, reads).into_iter().enumerate() {
            let id = format!("{name}/{j}");
            rules.push(json!({"id": id, "messages": [g.message], "flows": [g.flow], "permission": "allow",
                "key_exprs": g.keys}));
            ids.push(id);
        }
        subjects.push(json!({"id": name, "usernames": [name]}));
        let mut who = vec![name.clone()];
        if let (User::Router, Some(zid)) = (u, upstream) {
            subjects.push(json!({"id": "upstream", "zids": [zid]}));
            who.push("upstream".into());
        }
        policies.push(json!({"id": name, "rules": ids, "subjects": who}));
    }
    json!({"enabled": true, "default_permission": "deny", "rules": rules, "subjects": subjects,
        "policies": policies})
}

/// Every user of a run whose processes fly these agents (one each, or several UAVs): the
/// processes', `inject`, `bridge` and `router`.
pub fn users(processes: &[Vec<AgentId>]) -> Vec<User> {
    let mut v: Vec<User> = processes.iter().map(|p| User::of_process(p)).collect();
    v.extend([User::Inject, User::Bridge, User::Router]);
    v
}

fn password() -> std::io::Result<String> {
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut b)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// Writes a file only its owner can read.
/// Written whole or not at all (a temporary file renamed into place), so that a host
/// router or agent that reads it while the run writes never sees half of it.
/// An error names the file.
fn private(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    let named = |e: std::io::Error| std::io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    let mut f =
        std::fs::OpenOptions::new().write(true).create(true).truncate(true).mode(0o600).open(&tmp).map_err(named)?;
    f.write_all(text.as_bytes()).map_err(named)?;
    std::fs::rename(&tmp, path).map_err(named)
}

/// A client configuration holding one user's credentials.
fn client_file(user: &str, password: &str) -> String {
    let v = json!({"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}});
    format!("// decswarm: the credentials of `{user}` for this run only. Keep it private.\n{v:#}\n")
}

/// Merges `from` into `into`, object by object: both keep their keys (`transport/auth` and
/// `transport/unicast`), and a key in both that is not an object takes `from`'s value.
fn merge(into: &mut Value, from: Value) {
    match (into, from) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, v) in b {
                match a.get_mut(&k) {
                    Some(old) => merge(old, v),
                    None => drop(a.insert(k, v)),
                }
            }
        }
        (into, from) => *into = from,
    }
}

/// Writes a run's access directory (see the module doc) for the agents these processes fly,
/// and returns its path.
pub fn write(
    dir: &Path,
    run_id: &str,
    processes: &[Vec<AgentId>],
    reads: &Reads,
    shape: crate::guard::Shape,
) -> std::io::Result<PathBuf> {
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", dir.display())))?;
    let keys = Keys::new(run_id);
    let users = users(processes);
    let mut dictionary = String::new();
    let mut router_password = String::new();
    for &u in &users {
        let (name, pw) = (u.name(), password()?);
        dictionary.push_str(&format!("{name}:{pw}\n"));
        if u == User::Router {
            router_password = pw.clone();
        }
        private(&dir.join(format!("{name}.json5")), &client_file(&name, &pw))?;
    }
    // A zenoh id: 16 random bytes in hex, never all zero.
    let zid = format!("1{}", &password()?[1..]);
    let run_router = json!({"id": zid, "access_control": access_control(&users, &keys, reads, None)});
    let text = format!("// decswarm: run {run_id}'s router and its access rules.\n{run_router:#}\n");
    private(&dir.join("run-router.json5"), &text)?;
    let mut router = json!({
        "transport": {"auth": {"usrpwd": {"user": ROUTER, "password": router_password}}},
        "access_control": access_control(&users, &keys, reads, Some(&zid)),
    });
    // A host router guards its own clients as the run's router guards its own.
    merge(&mut router, crate::guard::section(shape));
    let text = format!("// decswarm: run {run_id}'s access rules, for a host router.\n{router:#}\n");
    private(&dir.join("router.json5"), &text)?;
    // Last: once `users.txt` is there, every file of the directory is whole.
    private(&dir.join("users.txt"), &dictionary)?;
    Ok(dir.to_path_buf())
}

/// Which router a configuration is closed for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The run's own router (the orchestrator's).
    Run,
    /// A host router that connects to the run's router.
    Host,
}

/// Closes a router's configuration with a run's access directory: the dictionary of
/// `users.txt` checks every session that opens, and the rules of `run-router.json5` (the
/// run's router) or `router.json5` (a host router) apply to each by its user name.
pub fn close(config: &mut zenoh::Config, dir: &Path, side: Side) -> Result<(), NetError> {
    let rules = dir.join(match side {
        Side::Run => "run-router.json5",
        Side::Host => "router.json5",
    });
    let text = std::fs::read_to_string(&rules).map_err(|e| {
        NetError::Config(format!("{}: cannot read: {e} (is it a run's access directory?)", rules.display()))
    })?;
    let v: Value = json5::from_str(&text).map_err(|e| NetError::Config(format!("{}: {e}", rules.display())))?;
    crate::layer_fragment(config, &v).map_err(|e| NetError::Config(format!("{}: {e}", rules.display())))?;
    let users = std::path::absolute(dir.join("users.txt")).map_err(|e| NetError::Config(e.to_string()))?;
    crate::layer(config, &json!({"transport": {"auth": {"usrpwd": {"dictionary_file": users}}}}))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules_of(v: &Value, user: &str) -> Vec<(String, String, Vec<String>)> {
        v["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["id"].as_str().unwrap().starts_with(&format!("{user}/")))
            .map(|r| {
                let keys = r["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_string());
                (r["flows"][0].as_str().unwrap().into(), r["messages"][0].as_str().unwrap().into(), keys.collect())
            })
            .collect()
    }

    #[test]
    fn a_uav_may_put_only_its_own_keys_and_zenoh_takes_the_rules() {
        let keys = Keys::new("r1");
        let agents = [vec![AgentId::WORLD], vec![AgentId::uav(0)], vec![AgentId::uav(3)]];
        let v = access_control(&users(&agents), &keys, &Reads::default(), None);
        let r = rules_of(&v, "uav-3");
        let puts: Vec<&String> = r.iter().filter(|(f, m, _)| f == "ingress" && m == "put").flat_map(|g| &g.2).collect();
        assert_eq!(puts, ["swarm/r1/uav/3/state", "swarm/r1/uav/3/control", "swarm/r1/metrics/uav/3/errors"]);
        let ingress: Vec<&String> = r.iter().filter(|(f, _, _)| f == "ingress").flat_map(|g| &g.2).collect();
        assert!(!ingress.iter().any(|k| k.contains("/uav/0/")), "nothing of uav-0's: {ingress:?}");
        let inject = rules_of(&v, "inject");
        assert_eq!(inject.len(), 3, "{inject:?}");
        // The bridge sends nothing but subscriptions and queries: no put, no token, no queryable.
        let bridge = rules_of(&v, "bridge");
        let sends: Vec<&str> = bridge.iter().filter(|(f, _, _)| f == "ingress").map(|(_, m, _)| m.as_str()).collect();
        assert_eq!(sends, ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]);
        let subs: Vec<&String> =
            bridge.iter().filter(|(f, m, _)| f == "ingress" && m == "declare_subscriber").flat_map(|g| &g.2).collect();
        assert_eq!(subs, ["swarm/r1/metrics/world/0"]);
        let queries = |v: &Value| -> Vec<String> {
            rules_of(v, "bridge")
                .into_iter()
                .filter(|(f, m, _)| f == "ingress" && m == "query")
                .flat_map(|g| g.2)
                .collect()
        };
        assert_eq!(queries(&v), ["swarm/r1/config"]);
        // With the goal input, it may also ask `ctl/goals`, and nothing more.
        let with_goals = access_control(&users(&agents), &keys, &Reads { goals_input: true, ..Reads::default() }, None);
        assert_eq!(queries(&with_goals), ["swarm/r1/config", "swarm/r1/ctl/goals"]);
        // Flying UAV 3, it may put what uav-3 may, and nothing of another UAV's.
        let flying = access_control(&users(&agents), &keys, &Reads { bridge_flies: vec![3], ..Reads::default() }, None);
        let puts: Vec<String> = rules_of(&flying, "bridge")
            .into_iter()
            .filter(|(f, m, _)| f == "ingress" && m == "put")
            .flat_map(|g| g.2)
            .collect();
        assert_eq!(puts, ["swarm/r1/uav/3/state", "swarm/r1/uav/3/control", "swarm/r1/metrics/uav/3/errors"]);
        // zenoh accepts the section, with default deny.
        let mut c = zenoh::Config::default();
        crate::layer(&mut c, &json!({ "access_control": v })).unwrap();
    }

    #[test]
    fn a_process_flying_several_uavs_may_put_their_keys_and_no_others() {
        let keys = Keys::new("r3");
        let procs = [vec![AgentId::WORLD], vec![AgentId::uav(0), AgentId::uav(1)], vec![AgentId::uav(2)]];
        let v = access_control(&users(&procs), &keys, &Reads::default(), None);
        let r = rules_of(&v, "uavs-0-1");
        let puts: Vec<&String> = r.iter().filter(|(f, m, _)| f == "ingress" && m == "put").flat_map(|g| &g.2).collect();
        assert_eq!(
            puts,
            [
                "swarm/r3/uav/0/state",
                "swarm/r3/uav/0/control",
                "swarm/r3/metrics/uav/0/errors",
                "swarm/r3/uav/1/state",
                "swarm/r3/uav/1/control",
                "swarm/r3/metrics/uav/1/errors"
            ]
        );
        let tokens: Vec<&String> =
            r.iter().filter(|(f, m, _)| f == "ingress" && m == "liveliness_token").flat_map(|g| &g.2).collect();
        assert_eq!(tokens, ["swarm/r3/alive/uav/0", "swarm/r3/alive/uav/1"]);
        let ingress: Vec<&String> = r.iter().filter(|(f, _, _)| f == "ingress").flat_map(|g| &g.2).collect();
        assert!(!ingress.iter().any(|k| k.contains("/uav/2/")), "nothing of uav-2's: {ingress:?}");
        assert!(rules_of(&v, "uav-0").is_empty() && !rules_of(&v, "uav-2").is_empty());
        let mut c = zenoh::Config::default();
        crate::layer(&mut c, &json!({ "access_control": v })).unwrap();
    }

    #[test]
    fn the_access_directory_is_private_and_closes_a_router_config() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("decswarm-access-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let shape = crate::guard::Shape { uavs: 1, targets: 0, sensors: 0, dim: 0 };
        write(&dir, "r2", &[vec![AgentId::WORLD], vec![AgentId::uav(0)]], &Reads::default(), shape).unwrap();
        for f in [
            "users.txt",
            "router.json5",
            "run-router.json5",
            "uav-0.json5",
            "world-0.json5",
            "inject.json5",
            "bridge.json5",
        ] {
            let mode = std::fs::metadata(dir.join(f)).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{f}");
        }
        let users = std::fs::read_to_string(dir.join("users.txt")).unwrap();
        assert_eq!(users.lines().count(), 5, "world, uav-0, inject, bridge, router");
        // A client file is a zenoh configuration as it stands.
        zenoh::Config::from_file(dir.join("uav-0.json5")).unwrap();
        for side in [Side::Run, Side::Host] {
            let mut c = zenoh::Config::default();
            close(&mut c, &dir, side).unwrap();
        }
        // A host router logs in to the run's as `router`, and takes the run's guard.
        let host: Value = json5::from_str(&std::fs::read_to_string(dir.join("router.json5")).unwrap()).unwrap();
        assert_eq!(host["transport"]["auth"]["usrpwd"]["user"], ROUTER);
        assert_eq!(host["transport"]["unicast"]["accept_pending"], crate::guard::ACCEPT_PENDING);
        assert!(host["low_pass_filter"].as_array().is_some_and(|f| !f.is_empty()));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
