//! `sarp certs make`: a test CA and one certificate per identity of a TLS deployment
//! (`deployments/tls/`), written as PEM files that the Zenoh configs name.
//!
//! Run again on the same directory it issues more identities (a new robot) with the CA it finds
//! there, and never overwrites a certificate or key unless told to (`--force`): a silently
//! replaced key would lock out the robot that holds the old one.

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use sarp_certs::{Authority, Identity, Validity};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The identities of `deployments/tls/`: one per service kind, the catch-all `services` user
/// (tests, tools), the operator, and the two demo robots; the same names as the usrpwd
/// deployment's users (`deployments/base-station/credentials.txt`).
pub const DEFAULT_CLIENTS: [&str; 10] = [
    "operator",
    "services",
    "perception-relay",
    "graph-fusion",
    "inference",
    "policy",
    "fleet-monitor",
    "recorder",
    "r1",
    "r2",
];

#[derive(Debug, Args)]
pub struct CertsArgs {
    #[command(subcommand)]
    command: CertsCommand,
}

#[derive(Debug, Subcommand)]
enum CertsCommand {
    /// Make (or extend) a directory of certificates: ca.pem and ca.key, and <name>.pem and
    /// <name>.key for every router and client. The certificate's common name is the name,
    /// which the router's access control matches (`cert_common_names`).
    Make(MakeArgs),
}

#[derive(Debug, Args)]
struct MakeArgs {
    /// The directory to write (created if missing). If it holds ca.pem and ca.key, that CA
    /// signs the new certificates; otherwise a new CA is made there.
    #[arg(long, value_name = "DIR", default_value = "deployments/tls/certs")]
    out: PathBuf,
    /// A client identity to issue (repeatable; default: the deployment's ten identities,
    /// operator, services, the six service kinds, r1 and r2).
    #[arg(long = "client", value_name = "NAME")]
    clients: Vec<String>,
    /// A router identity to issue (repeatable; default: `router`, unless --client is given).
    /// Routers also connect to one another as clients in a mesh.
    #[arg(long = "router", value_name = "NAME")]
    routers: Vec<String>,
    /// A host name or IP address that clients use to reach the routers (repeatable; default:
    /// localhost and 127.0.0.1). Clients check it against the router's certificate.
    #[arg(long = "host", value_name = "HOST")]
    hosts: Vec<String>,
    /// The new CA's common name.
    #[arg(long, default_value = "sarp-test-ca")]
    ca_name: String,
    /// How long the certificates are valid, in days.
    #[arg(long, default_value_t = 365)]
    days: u32,
    /// Replace certificates and keys that already exist (their holders are locked out).
    #[arg(long)]
    force: bool,
}

pub fn run(args: &CertsArgs) -> anyhow::Result<()> {
    match &args.command {
        CertsCommand::Make(a) => make(a),
    }
}

fn make(args: &MakeArgs) -> anyhow::Result<()> {
    let validity = Validity::days_from(time::OffsetDateTime::now_utc(), args.days)?;
    let identities = identities(args)?;
    let dir = &args.out;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let (ca_pem, ca_key) = (dir.join("ca.pem"), dir.join("ca.key"));
    // Nothing is written until every file's fate is known: no half-made directory.
    let taken: Vec<&str> = identities
        .iter()
        .filter(|who| {
            ["pem", "key"]
                .iter()
                .any(|ext| dir.join(format!("{}.{ext}", who.name)).exists())
        })
        .map(|who| who.name.as_str())
        .collect();
    if !taken.is_empty() && !args.force {
        bail!(
            "{} already ha{} a certificate or key in {} (--force replaces them, locking out \
             whoever holds the old keys)",
            taken.join(", "),
            if taken.len() == 1 { "s" } else { "ve" },
            dir.display()
        );
    }
    let ca = match (ca_pem.exists(), ca_key.exists()) {
        (true, true) => {
            let cert = read(&ca_pem)?;
            let key = read(&ca_key)?;
            let ca = Authority::from_pem(&cert, &key)
                .with_context(|| format!("loading the CA from {}", dir.display()))?;
            println!("CA       {} (existing)", ca_pem.display());
            ca
        }
        (false, false) => {
            let ca = Authority::new(&args.ca_name, validity)?;
            write(&ca_pem, ca.cert_pem(), false)?;
            write(&ca_key, &ca.key_pem(), true)?;
            println!(
                "CA       {} (new, CN={}; keep ca.key off the robots)",
                ca_pem.display(),
                args.ca_name
            );
            ca
        }
        (true, false) | (false, true) => bail!(
            "{} has only one of ca.pem and ca.key: restore the other, or use another --out",
            dir.display()
        ),
    };
    for who in &identities {
        let issued = ca.issue(who, validity)?;
        let cert = dir.join(format!("{}.pem", who.name));
        write(&cert, &issued.cert_pem, false)?;
        write(
            &dir.join(format!("{}.key", who.name)),
            &issued.key_pem,
            true,
        )?;
        let role = match &who.role {
            sarp_certs::Role::Client => "client".to_owned(),
            sarp_certs::Role::Router { hosts } => format!("router for {}", hosts.join(", ")),
        };
        println!("{:<8} {} (CN={})", role, cert.display(), who.name);
    }
    println!(
        "valid until {} ({} days)",
        validity.not_after.date(),
        args.days
    );
    Ok(())
}

fn identities(args: &MakeArgs) -> anyhow::Result<Vec<Identity>> {
    let hosts = if args.hosts.is_empty() {
        vec!["localhost".to_owned(), "127.0.0.1".to_owned()]
    } else {
        args.hosts.clone()
    };
    let routers: Vec<String> = match (args.routers.is_empty(), args.clients.is_empty()) {
        (false, _) => args.routers.clone(),
        (true, true) => vec!["router".to_owned()],
        // Adding clients only (a new robot): no new router certificate.
        (true, false) => vec![],
    };
    let clients: Vec<String> = if args.clients.is_empty() && args.routers.is_empty() {
        DEFAULT_CLIENTS.iter().map(|s| (*s).to_owned()).collect()
    } else {
        args.clients.clone()
    };
    let out: Vec<Identity> = routers
        .into_iter()
        .map(|r| Identity::router(r, hosts.clone()))
        .chain(clients.into_iter().map(Identity::client))
        .collect();
    for who in &out {
        sarp_certs::check_name(&who.name)?;
        if who.name == "ca" {
            bail!("identity \"ca\": the name is taken by the CA's own files (ca.pem, ca.key)");
        }
    }
    let mut names: Vec<&str> = out.iter().map(|w| w.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        bail!("identity {:?} is named twice", w[0]);
    }
    Ok(out)
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

/// Writes `text` to `path`; a private key is readable by its owner only (on Unix).
fn write(path: &Path, text: &str, secret: bool) -> anyhow::Result<()> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    if secret {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    #[cfg(not(unix))]
    let _ = secret;
    let mut file = options
        .open(path)
        .with_context(|| format!("writing {}", path.display()))?;
    #[cfg(unix)]
    if secret {
        // `mode` applies only when the file is created: tighten a replaced key too.
        use std::os::unix::fs::PermissionsExt;
        file.set_permissions(std::fs::Permissions::from_mode(0o600))
            .with_context(|| format!("restricting {}", path.display()))?;
    }
    file.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}
