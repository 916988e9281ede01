//! A secured swarm (`--secure DIR`): QUIC links only (TLS 1.3), both ends showing a
//! certificate of the run's own CA (mutual TLS), and zenoh's access control,
//! deny by default, generated here from the run's name and robot count so that
//! each process may say only what its role says.
//!
//! `DIR` is made by `coordinator certs`: `ca.pem`, one `<name>.pem` /
//! `<name>.key` per process (names below), and [`MANIFEST`]. The names are the
//! certificates' common names, which the access control matches exactly.
//!
//! What each peer accepts from a direct neighbour (every peer filters what its
//! neighbours send it; peers do not relay, so nothing reaches it another way):
//!
//! | from | may put | liveliness tokens | queryables and replies |
//! |---|---|---|---|
//! | `world` | every robot's observations, arena telemetry, faults | `alive/world/0` | none |
//! | `agent-k` | robot k's commands, reports, final report, leave and join notices, status; any best or state; faults | `alive/agent/k`, `started/k`, `alive/agent/k/back` | the experiment, `history/k`, bests and states (a record asked for again) |
//! | `coordinator` | collected, curve rows, faults, requests to leave (`coordinator leave`) | `alive/coordinator/0` | the experiment |
//! | `viewer` | nothing | none | none |
//!
//! Members (world, agents, coordinator) may subscribe to and query anything of
//! the run; a viewer may subscribe only to the telemetry and the liveliness
//! tokens, and is sent nothing else. Anyone else, whatever their certificate,
//! gets nothing in or out. Bests and states come from any agent because an agent
//! that adopts a dead neighbour's particles publishes them.

use std::path::{Path, PathBuf};

use anyhow::Context;
use protocol::keys::{self, pattern, Role};
use protocol::RobotId;
use serde::{Deserialize, Serialize};

/// The file in a certificate folder that says which run it is for.
pub const MANIFEST: &str = "swarm.json";
/// The run's CA certificate in a certificate folder.
pub const CA: &str = "ca.pem";
/// The largest message a secured session accepts, in bytes: twice the largest
/// message the codec decodes ([`protocol::MAX_MESSAGE_BYTES`]), which leaves room
/// for the JSON telemetry of an arena of 64 robots (about 25 kB). zenoh's default
/// is 1 GiB, which a peer could make us buffer.
pub const MAX_MESSAGE_BYTES: usize = 2 * protocol::MAX_MESSAGE_BYTES;

/// Who a process is in a secured run: its certificate's common name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Identity {
    /// `world`: the simulator.
    World,
    /// `coordinator`: `coordinator run` or `attach`.
    Coordinator,
    /// `agent-<k>`: the agent of robot k.
    Agent(RobotId),
    /// `viewer`: `coordinator view` or any other watcher; may only listen.
    Viewer,
}

impl Identity {
    /// The common name of this identity's certificate.
    pub fn name(self) -> String {
        match self {
            Identity::World => "world".into(),
            Identity::Coordinator => "coordinator".into(),
            Identity::Agent(k) => format!("agent-{k}"),
            Identity::Viewer => "viewer".into(),
        }
    }

    /// Every identity of a run of `robots` robots.
    pub fn all(robots: u16) -> Vec<Identity> {
        let mut v = vec![Identity::World, Identity::Coordinator];
        v.extend((0..robots).map(Identity::Agent));
        v.push(Identity::Viewer);
        v
    }
}

/// What a certificate folder is for (its [`MANIFEST`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The run whose keys the access control names.
    pub run: String,
    /// Robots: there is a certificate `agent-k` for each k below it.
    pub robots: u16,
    /// When the certificates stop being valid, in seconds since the Unix epoch.
    pub not_after_unix: u64,
    /// The same, for people (RFC 3339).
    pub not_after: String,
    /// The addresses (and names) in every certificate's subject alternative
    /// names, by certificate name: what peers may dial a process at.
    pub addresses: std::collections::BTreeMap<String, Vec<String>>,
}

/// This process in a secured run: the folder, the run and who it is.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// The certificate folder.
    pub dir: PathBuf,
    /// The run this process takes part in (`--run`).
    pub run: String,
    /// Who it is.
    pub identity: Identity,
}

/// The certificate file of `name` in `dir`.
pub fn cert_file(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.pem"))
}

/// The private key file of `name` in `dir`.
pub fn key_file(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.key"))
}

/// Reads the manifest of `dir` and checks that the folder holds this member's
/// certificate and key for this run, still valid, the key readable by its
/// owner only.
pub fn check(member: &Member) -> anyhow::Result<Manifest> {
    let dir = &member.dir;
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {} (make the folder with `coordinator certs --run {} --robots N --out {}`)",
            path.display(),
            member.run,
            dir.display()
        )
    })?;
    let m: Manifest = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a certificate manifest", path.display()))?;
    if m.run != member.run {
        anyhow::bail!(
            "the certificates in {} are for run `{}`, not `{}`: the access control names the run's keys; \
             make a folder for this run with `coordinator certs --run {}`",
            dir.display(),
            m.run,
            member.run,
            member.run
        );
    }
    if let Identity::Agent(k) = member.identity {
        if k >= m.robots {
            anyhow::bail!(
                "the certificates in {} are for {} robots (agent-0 … agent-{}): there is none for agent {k}",
                dir.display(),
                m.robots,
                m.robots.saturating_sub(1)
            );
        }
    }
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    if now >= m.not_after_unix {
        anyhow::bail!(
            "the certificates in {} expired at {}: make new ones with `coordinator certs` \
             (they are short-lived on purpose)",
            dir.display(),
            m.not_after
        );
    }
    let name = member.identity.name();
    for f in [dir.join(CA), cert_file(dir, &name), key_file(dir, &name)] {
        if !f.is_file() {
            anyhow::bail!(
                "{} is missing: a `{name}` needs ca.pem, {name}.pem and {name}.key from `coordinator certs`",
                f.display()
            );
        }
    }
    check_owner_only(&key_file(dir, &name))?;
    Ok(m)
}

#[cfg(unix)]
fn check_owner_only(key: &Path) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(key)?.permissions().mode();
    if mode & 0o077 != 0 {
        anyhow::bail!(
            "{} can be read by others (mode {:o}): `chmod 600` it; a private key must be its owner's only",
            key.display(),
            mode & 0o777
        );
    }
    Ok(())
}

#[cfg(not(unix))]
fn check_owner_only(_key: &Path) -> anyhow::Result<()> {
    Ok(())
}

/// The endpoint `e` for a secured session: `tcp/…` given as a default becomes
/// `quic/…`; anything given by the user must be `quic/…` already.
pub fn endpoint(e: &str, default: bool) -> anyhow::Result<String> {
    if e.starts_with("quic/") {
        return Ok(e.to_string());
    }
    match e.strip_prefix("tcp/") {
        Some(rest) if default => Ok(format!("quic/{rest}")),
        _ => anyhow::bail!(
            "`{e}`: a secured session (--secure) opens and accepts only QUIC links (TLS 1.3 inside, \
             mutual authentication); write the endpoint as quic/HOST:PORT"
        ),
    }
}

/// Sets QUIC with its TLS, the message size limit and the access control of `member` on
/// `c` (after [`check`]).
pub fn apply(c: &mut zenoh::Config, member: &Member, manifest: &Manifest) -> anyhow::Result<()> {
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh configuration `{key}` = {value}: {e}"))
    };
    let path =
        |p: PathBuf| serde_json::to_string(&p.display().to_string()).expect("strings encode");
    let name = member.identity.name();
    let dir = &member.dir;
    // QUIC, not zenoh's TLS-over-TCP link: that one (1.10.2) shares one rustls
    // stream between its reader and writer through an `UnsafeCell`
    // (eclipse-zenoh/zenoh#2557), and crashed here; quinn keeps the two
    // apart. The QUIC link reads the same `tls` settings.
    set(c, "transport/link/protocols", r#"["quic"]"#.into())?;
    set(
        c,
        "transport/link/tls/root_ca_certificate",
        path(dir.join(CA)),
    )?;
    for side in ["listen", "connect"] {
        set(
            c,
            &format!("transport/link/tls/{side}_certificate"),
            path(cert_file(dir, &name)),
        )?;
        set(
            c,
            &format!("transport/link/tls/{side}_private_key"),
            path(key_file(dir, &name)),
        )?;
    }
    set(c, "transport/link/tls/enable_mtls", "true".into())?;
    set(
        c,
        "transport/link/tls/verify_name_on_connect",
        "true".into(),
    )?;
    set(
        c,
        "transport/link/tls/close_link_on_expiration",
        "true".into(),
    )?;
    set(
        c,
        "transport/link/rx/max_message_size",
        MAX_MESSAGE_BYTES.to_string(),
    )?;
    set(
        c,
        "access_control",
        acl(&manifest.run, manifest.robots).to_string(),
    )?;
    Ok(())
}

/// Every kind of message zenoh's access control knows.
const ALL: [&str; 9] = [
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

/// What one subject may send (ingress) and be sent (egress).
struct Grant {
    subject: String,
    ingress: Vec<(Vec<&'static str>, Vec<String>)>,
    egress: Vec<(Vec<&'static str>, Vec<String>)>,
}

fn grants(run: &str, robots: u16) -> Vec<Grant> {
    let listen = vec![
        "declare_subscriber",
        "declare_liveliness_subscriber",
        "liveliness_query",
        "query",
    ];
    let member =
        |subject: String, puts: Vec<String>, tokens: Vec<String>, serves: Vec<String>| -> Grant {
            let mut ingress = vec![
                (listen.clone(), vec![pattern::run(run)]),
                (vec!["put"], puts),
                (vec!["liveliness_token"], tokens),
            ];
            if !serves.is_empty() {
                ingress.push((vec!["declare_queryable", "reply"], serves));
            }
            Grant {
                subject,
                ingress,
                egress: vec![(ALL.to_vec(), vec![pattern::run(run)])],
            }
        };
    let t = keys::telemetry::fault(run);
    let mut v = vec![
        member(
            Identity::World.name(),
            vec![
                pattern::observations(run),
                keys::telemetry::arena(run),
                t.clone(),
            ],
            vec![keys::alive(run, Role::World, 0)],
            vec![],
        ),
        member(
            Identity::Coordinator.name(),
            vec![
                keys::collected(run),
                keys::telemetry::iteration(run),
                pattern::leave_requests(run),
                t.clone(),
            ],
            vec![keys::alive(run, Role::Coordinator, 0)],
            vec![keys::config(run)],
        ),
    ];
    for k in 0..robots {
        v.push(member(
            Identity::Agent(k).name(),
            vec![
                keys::command(run, k),
                keys::report(run, k),
                keys::final_report(run, k),
                keys::leave(run, k),
                keys::join(run, k),
                pattern::bests(run),
                pattern::states(run),
                keys::telemetry::agent(run, k),
                t.clone(),
            ],
            vec![
                keys::alive(run, Role::Agent, k as u32),
                keys::started(run, k),
                keys::back(run, k),
            ],
            // The experiment, its history, and its records asked for again.
            vec![
                keys::config(run),
                keys::history(run, k),
                pattern::bests(run),
                pattern::states(run),
            ],
        ));
    }
    v.push(Grant {
        subject: Identity::Viewer.name(),
        ingress: vec![
            (vec!["declare_subscriber"], vec![keys::telemetry::all(run)]),
            (
                vec!["declare_liveliness_subscriber", "liveliness_query"],
                vec![pattern::alive(run)],
            ),
        ],
        egress: vec![
            (vec!["put"], vec![keys::telemetry::all(run)]),
            (vec!["liveliness_token"], vec![pattern::alive(run)]),
        ],
    });
    v
}

/// The access control of run `run` with `robots` robots, as zenoh's
/// `access_control` configuration: enabled, deny by default, one subject per
/// certificate name, the rules of the table above.
pub fn acl(run: &str, robots: u16) -> serde_json::Value {
    use serde_json::json;
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for g in grants(run, robots) {
        let mut ids = Vec::new();
        for (flow, list) in [("ingress", &g.ingress), ("egress", &g.egress)] {
            for (i, (messages, key_exprs)) in list.iter().enumerate() {
                let id = format!("{}-{flow}-{i}", g.subject);
                rules.push(json!({
                    "id": id,
                    "messages": messages,
                    "flows": [flow],
                    "key_exprs": key_exprs,
                    "permission": "allow",
                }));
                ids.push(id);
            }
        }
        subjects.push(json!({ "id": g.subject, "cert_common_names": [g.subject] }));
        policies.push(json!({ "id": g.subject, "rules": ids, "subjects": [g.subject] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The (flow, message, key) triples `subject` is allowed.
    fn allowed(acl: &serde_json::Value, subject: &str) -> Vec<(String, String, String)> {
        let policy = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["subjects"][0] == subject)
            .unwrap();
        let mut out = Vec::new();
        for id in policy["rules"].as_array().unwrap() {
            let rule = acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| &r["id"] == id)
                .unwrap();
            for f in rule["flows"].as_array().unwrap() {
                for m in rule["messages"].as_array().unwrap() {
                    for k in rule["key_exprs"].as_array().unwrap() {
                        out.push((
                            f.as_str().unwrap().into(),
                            m.as_str().unwrap().into(),
                            k.as_str().unwrap().into(),
                        ));
                    }
                }
            }
        }
        out
    }

    fn puts(acl: &serde_json::Value, subject: &str) -> Vec<String> {
        allowed(acl, subject)
            .into_iter()
            .filter(|(f, m, _)| f == "ingress" && m == "put")
            .map(|(_, _, k)| k)
            .collect()
    }

    #[test]
    fn only_the_world_may_put_observations_and_an_agent_only_its_own_robots_keys() {
        let acl = acl("r", 8);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["enabled"], true);
        assert!(puts(&acl, "world").contains(&"swarm/r/robot/*/obs".to_string()));
        let a3 = puts(&acl, "agent-3");
        for own in [
            "swarm/r/robot/3/cmd",
            "swarm/r/report/3",
            "swarm/r/final/3",
            "swarm/r/leave/3",
            "swarm/r/join/3",
            "swarm/r/telemetry/agent/3",
            "swarm/r/pso/best/*",
            "swarm/r/pso/state/*",
        ] {
            assert!(a3.contains(&own.to_string()), "{own}: {a3:?}");
        }
        // Nothing of another robot, nothing of the world's or the coordinator's.
        for k in &a3 {
            assert!(!k.contains("/5") && !k.contains("obs") && !k.contains("collected"));
        }
        let tokens: Vec<String> = allowed(&acl, "agent-3")
            .into_iter()
            .filter(|(f, m, _)| f == "ingress" && m == "liveliness_token")
            .map(|(_, _, k)| k)
            .collect();
        assert_eq!(
            tokens,
            [
                "swarm/r/alive/agent/3",
                "swarm/r/started/3",
                "swarm/r/alive/agent/3/back"
            ]
        );
        // It serves the experiment, its history, and its records asked for again.
        let serves: Vec<String> = allowed(&acl, "agent-3")
            .into_iter()
            .filter(|(f, m, _)| f == "ingress" && m == "declare_queryable")
            .map(|(_, _, k)| k)
            .collect();
        assert_eq!(
            serves,
            [
                "swarm/r/config",
                "swarm/r/history/3",
                "swarm/r/pso/best/*",
                "swarm/r/pso/state/*"
            ]
        );
        assert!(puts(&acl, "coordinator").contains(&"swarm/r/collected".to_string()));
        assert!(!puts(&acl, "coordinator").iter().any(|k| k.contains("pso")));
        // Only the coordinator (`coordinator leave`) may ask a robot to leave.
        assert!(puts(&acl, "coordinator").contains(&"swarm/r/robot/*/leave".to_string()));
        assert!(!a3
            .iter()
            .any(|k| k.ends_with("/leave") && k.contains("robot")));
    }

    #[test]
    fn a_viewer_may_only_listen_and_hears_only_telemetry_and_liveliness() {
        let acl = acl("r", 2);
        let v = allowed(&acl, "viewer");
        assert!(v
            .iter()
            .filter(|(f, _, _)| f == "ingress")
            .all(|(_, m, _)| m.starts_with("declare_") || m == "liveliness_query"));
        assert!(v
            .iter()
            .filter(|(f, _, _)| f == "egress")
            .all(|(_, _, k)| k == "swarm/r/telemetry/**" || k == "swarm/r/alive/**"));
    }

    #[test]
    fn the_rules_name_every_subject_once_with_unique_rule_ids_and_parse_as_zenoh_configuration() {
        let acl = acl("run-1", 4);
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        let names: Vec<String> = Identity::all(4).into_iter().map(Identity::name).collect();
        let mut sorted = names.clone();
        sorted.sort();
        let mut got: Vec<String> = subjects.iter().map(|s| s.to_string()).collect();
        got.sort();
        assert_eq!(got, sorted);
        let mut ids: Vec<&str> = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["id"].as_str().unwrap())
            .collect();
        let n = ids.len();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), n);
        // zenoh itself accepts it (unknown fields or a bad key expression fail here).
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl.to_string()).unwrap();
    }

    #[test]
    fn defaults_become_quic_and_a_plain_endpoint_given_by_hand_is_refused() {
        assert_eq!(
            endpoint("tcp/127.0.0.1:7447", true).unwrap(),
            "quic/127.0.0.1:7447"
        );
        assert_eq!(
            endpoint("quic/10.0.0.1:7447", false).unwrap(),
            "quic/10.0.0.1:7447"
        );
        let e = endpoint("tcp/10.0.0.1:7447", false).unwrap_err();
        assert!(e.to_string().contains("quic/HOST:PORT"), "{e}");
    }

    #[test]
    fn a_folder_for_another_run_or_too_few_robots_or_expired_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("secure-check-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let far = u64::MAX / 2;
        let write = |not_after_unix: u64| {
            let m = Manifest {
                run: "r".into(),
                robots: 2,
                not_after_unix,
                not_after: "then".into(),
                addresses: Default::default(),
            };
            std::fs::write(dir.join(MANIFEST), serde_json::to_string(&m).unwrap()).unwrap();
        };
        write(far);
        for f in ["ca.pem", "agent-1.pem", "agent-1.key"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        let member = |run: &str, identity| Member {
            dir: dir.clone(),
            run: run.into(),
            identity,
        };
        let err = |m: Member| check(&m).unwrap_err().to_string();
        assert!(err(member("q", Identity::Agent(1))).contains("for run `r`, not `q`"));
        assert!(err(member("r", Identity::Agent(2))).contains("none for agent 2"));
        assert!(err(member("r", Identity::World)).contains("world.pem is missing"));
        use std::os::unix::fs::PermissionsExt;
        let key = dir.join("agent-1.key");
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(err(member("r", Identity::Agent(1))).contains("chmod 600"));
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(check(&member("r", Identity::Agent(1))).unwrap().robots, 2);
        write(1);
        assert!(err(member("r", Identity::Agent(1))).contains("expired"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
