//! `coordinator certs`: a certificate authority per run and one short-lived
//! certificate per process (`world`, `coordinator`, `agent-0` … `agent-{N−1}`,
//! `viewer`), for `--secure` ([`bus::secure`]). The CA's private key lives only
//! in memory while the folder is made: nobody can issue another certificate for
//! the run afterwards, and a new folder means a new CA.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use bus::secure::{self, Identity, Manifest};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use time::OffsetDateTime;

/// The addresses every certificate holds, so that a run on one machine needs
/// no `--san`.
pub const LOOPBACK: [&str; 3] = ["127.0.0.1", "::1", "localhost"];

/// How much earlier than now certificates start being valid: robots' clocks
/// differ by a little.
pub const CLOCK_SKEW: Duration = Duration::from_secs(300);

/// A run's certificate authority, in memory.
pub struct Ca {
    issuer: Issuer<'static, KeyPair>,
    pem: String,
}

impl Ca {
    /// A new CA for run `run`, valid from `not_before` to `not_after`.
    pub fn new(
        run: &str,
        not_before: OffsetDateTime,
        not_after: OffsetDateTime,
    ) -> anyhow::Result<Ca> {
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params
            .distinguished_name
            .push(DnType::CommonName, format!("swarm {run} CA"));
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        params.not_before = not_before;
        params.not_after = not_after;
        let key = KeyPair::generate()?;
        let cert = params.self_signed(&key)?;
        Ok(Ca {
            pem: cert.pem(),
            issuer: Issuer::new(params, key),
        })
    }

    /// The CA certificate (PEM).
    pub fn pem(&self) -> &str {
        &self.pem
    }

    /// A certificate (PEM) and its private key (PEM) for common name `name`,
    /// with `sans` as its subject alternative names (IP addresses or DNS
    /// names), for both ends of a mutual TLS link.
    pub fn issue(
        &self,
        name: &str,
        sans: &[String],
        not_before: OffsetDateTime,
        not_after: OffsetDateTime,
    ) -> anyhow::Result<(String, String)> {
        let mut params = CertificateParams::new(sans.to_vec())
            .with_context(|| format!("subject alternative names {sans:?}"))?;
        params.distinguished_name.push(DnType::CommonName, name);
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        params.not_before = not_before;
        params.not_after = not_after;
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &self.issuer)?;
        Ok((cert.pem(), key.serialize_pem()))
    }
}

/// What `coordinator certs` makes.
#[derive(Debug, Clone)]
pub struct Issue {
    /// The run.
    pub run: String,
    /// Robots: one agent certificate each.
    pub robots: u16,
    /// How long the certificates are valid from now.
    pub valid_for: Duration,
    /// Addresses for every certificate, besides [`LOOPBACK`].
    pub sans: Vec<String>,
    /// Addresses for one certificate only, by name.
    pub sans_of: BTreeMap<String, Vec<String>>,
}

/// Parses `--san`: `ADDR` (every certificate) or `NAME=ADDR` (one).
pub fn parse_san(s: &str) -> Result<(Option<String>, String), String> {
    let (name, addr) = match s.split_once('=') {
        Some((n, a)) => (Some(n.to_string()), a),
        None => (None, s),
    };
    let is_ip = addr.parse::<std::net::IpAddr>().is_ok();
    let bad_char = |c: char| c.is_whitespace() || c == '/' || (c == ':' && !is_ip);
    if addr.is_empty() || addr.contains(bad_char) {
        return Err(format!(
            "`{s}`: give an IP address or host name (no port), optionally as NAME=ADDR for one certificate"
        ));
    }
    Ok((name, addr.to_string()))
}

/// Makes the folder `out` of `plan`: `ca.pem`, `<name>.pem` and `<name>.key`
/// for every process (keys readable by the owner only, the folder too), and the
/// manifest. An existing certificate folder is replaced; any other non-empty
/// folder is refused.
pub fn write(plan: &Issue, out: &Path) -> anyhow::Result<Manifest> {
    write_keeping_ca(plan, out).map(|(m, _)| m)
}

/// [`write()`], and the CA (for tests that issue more certificates of the run).
pub fn write_keeping_ca(plan: &Issue, out: &Path) -> anyhow::Result<(Manifest, Ca)> {
    if !protocol::is_run_name(&plan.run) {
        anyhow::bail!(
            "run name `{}`: use 1 to 64 letters, digits, `-` or `_` (it is a chunk of every key)",
            plan.run
        );
    }
    if plan.robots == 0 {
        anyhow::bail!("--robots must be at least 1");
    }
    let names: Vec<String> = Identity::all(plan.robots)
        .into_iter()
        .map(Identity::name)
        .collect();
    if let Some(unknown) = plan.sans_of.keys().find(|n| !names.contains(n)) {
        anyhow::bail!(
            "--san {unknown}=…: there is no certificate `{unknown}` (names: world, coordinator, agent-0 … agent-{}, viewer)",
            plan.robots - 1
        );
    }
    if out.exists() {
        let empty = std::fs::read_dir(out)?.next().is_none();
        if !empty && !out.join(secure::MANIFEST).exists() {
            anyhow::bail!(
                "{} exists and is not a certificate folder: give a new or empty folder",
                out.display()
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    restrict(out, 0o700)?;
    let now = OffsetDateTime::now_utc();
    let not_before = now - CLOCK_SKEW;
    let not_after = now + plan.valid_for;
    let ca = Ca::new(&plan.run, not_before, not_after)?;
    write_file(&out.join(secure::CA), ca.pem(), 0o644)?;
    let mut addresses = BTreeMap::new();
    for name in &names {
        let mut sans: Vec<String> = LOOPBACK.iter().map(|s| s.to_string()).collect();
        sans.extend(plan.sans.iter().cloned());
        sans.extend(plan.sans_of.get(name).into_iter().flatten().cloned());
        sans.dedup();
        let (cert, key) = ca.issue(name, &sans, not_before, not_after)?;
        write_file(&secure::cert_file(out, name), &cert, 0o644)?;
        write_file(&secure::key_file(out, name), &key, 0o600)?;
        addresses.insert(name.clone(), sans);
    }
    let manifest = Manifest {
        run: plan.run.clone(),
        robots: plan.robots,
        not_after_unix: not_after.unix_timestamp().max(0) as u64,
        not_after: not_after
            .format(&time::format_description::well_known::Rfc3339)
            .unwrap_or_default(),
        addresses,
    };
    write_file(
        &out.join(secure::MANIFEST),
        &serde_json::to_string_pretty(&manifest)?,
        0o644,
    )?;
    Ok((manifest, ca))
}

/// Writes `text` to `path` with permissions `mode`, set before any byte is
/// written (a key is never readable by others, not even for a moment).
pub fn write_file(path: &Path, text: &str, mode: u32) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    f.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    restrict(path, mode)
}

fn restrict(path: &Path, mode: u32) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
        .with_context(|| format!("setting the permissions of {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Issue {
        Issue {
            run: "r".into(),
            robots: 3,
            valid_for: Duration::from_secs(3600),
            sans: vec!["10.0.0.1".into()],
            sans_of: [("agent-2".to_string(), vec!["robot2.lab".to_string()])].into(),
        }
    }

    #[test]
    fn the_folder_holds_one_certificate_per_process_with_owner_only_keys() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let m = write(&plan(), &dir).unwrap();
        assert_eq!(m.robots, 3);
        for name in [
            "world",
            "coordinator",
            "agent-0",
            "agent-1",
            "agent-2",
            "viewer",
        ] {
            let cert = std::fs::read_to_string(secure::cert_file(&dir, name)).unwrap();
            assert!(cert.starts_with("-----BEGIN CERTIFICATE-----"));
            let key = secure::key_file(&dir, name);
            assert!(std::fs::read_to_string(&key)
                .unwrap()
                .contains("PRIVATE KEY"));
            let mode = std::fs::metadata(&key).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{name}.key");
        }
        assert!(!dir.join("agent-3.pem").exists());
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        assert_eq!(
            m.addresses["agent-2"],
            ["127.0.0.1", "::1", "localhost", "10.0.0.1", "robot2.lab"]
        );
        assert_eq!(
            m.addresses["agent-1"],
            ["127.0.0.1", "::1", "localhost", "10.0.0.1"]
        );
        // The folder passes the check every secured process makes.
        let member = secure::Member {
            dir: dir.clone(),
            run: "r".into(),
            identity: Identity::Agent(2),
        };
        assert_eq!(secure::check(&member).unwrap(), m);
        // Made again, it is replaced by a new CA.
        let ca = std::fs::read_to_string(dir.join("ca.pem")).unwrap();
        write(&plan(), &dir).unwrap();
        assert_ne!(std::fs::read_to_string(dir.join("ca.pem")).unwrap(), ca);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_flags_are_refused_with_what_to_write() {
        assert_eq!(parse_san("10.0.0.5").unwrap(), (None, "10.0.0.5".into()));
        assert_eq!(
            parse_san("agent-4=10.0.0.5").unwrap(),
            (Some("agent-4".into()), "10.0.0.5".into())
        );
        assert_eq!(parse_san("::1").unwrap(), (None, "::1".into()));
        assert!(parse_san("10.0.0.5:7447").is_err());
        assert!(parse_san("tls/10.0.0.5").is_err());
        let mut p = plan();
        p.sans_of = [("agent-9".to_string(), vec!["x".to_string()])].into();
        let dir = std::env::temp_dir().join(format!("certs-bad-{}", std::process::id()));
        let e = write(&p, &dir).unwrap_err().to_string();
        assert!(e.contains("no certificate `agent-9`"), "{e}");
    }
}
