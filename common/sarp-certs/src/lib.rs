//! The fleet's certificate authority, for Zenoh's TLS transport with mutual authentication.
//!
//! Over TLS with `enable_mtls`, the router learns who a client is from the common name (CN) of
//! the certificate it presents, and its access control names subjects by that CN
//! (`cert_common_names` in `deployments/tls/router.json5`), as the usrpwd deployment names them
//! by user. So each identity of a deployment (a service kind, a robot, the operator, a router)
//! gets its own key and a certificate whose CN is exactly the identity's name, signed by one CA
//! that every router and client trusts. A client whose certificate another CA signed fails the
//! handshake and never links.
//!
//! This crate only makes PEM text, with no file I/O, so that what it makes is tested without a
//! file system or a network: `sarp certs make` writes the files (private keys mode 0600).
//! Keys are ECDSA P-256 (rustls on ring verifies them; the router's TLS 1.3 link needs nothing
//! else). Certificates are for a test or lab fleet: no revocation lists, no intermediate CA;
//! a production fleet's PKI issues its own and the configs take them unchanged.

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose, SanType,
};
use std::fmt;
use time::{Duration, OffsetDateTime};

/// What can go wrong making or loading certificates.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    /// An identity's name cannot be a common name the router's ACL compares exactly.
    #[error(
        "identity {name:?}: expected 1-64 characters of A-Z a-z 0-9 . _ - (it is the \
         certificate's common name, which the router's access control matches exactly)"
    )]
    BadName { name: String },
    /// A host name for a router's certificate is neither a DNS name nor an IP address.
    #[error("host {host:?}: expected a DNS name (e.g. localhost) or an IP address")]
    BadHost { host: String },
    /// A router certificate needs at least one host: clients check the name they connect to.
    #[error("router {name:?}: no host names (clients check the router's name on connect)")]
    NoHosts { name: String },
    /// The validity must be at least one day.
    #[error("validity of {days} days: expected at least 1")]
    BadValidity { days: u32 },
    /// A CA certificate or key given to load is not what it should be.
    #[error("the CA {what}: {reason}")]
    BadCa { what: &'static str, reason: String },
    /// rcgen refused to make a key or certificate.
    #[error("making {what}: {source}")]
    Rcgen {
        what: String,
        #[source]
        source: rcgen::Error,
    },
}

fn rcgen_err(what: impl Into<String>) -> impl FnOnce(rcgen::Error) -> CertError {
    let what = what.into();
    move |source| CertError::Rcgen { what, source }
}

/// When certificates start and stop being valid.
///
/// Passed in rather than read from the clock, so that what the library makes depends only on
/// its inputs (and the random keys).
#[derive(Debug, Clone, Copy)]
pub struct Validity {
    /// The start: one hour before `now`, so that a clock a little behind still accepts it.
    pub not_before: OffsetDateTime,
    /// The end.
    pub not_after: OffsetDateTime,
}

impl Validity {
    /// Valid from an hour before `now` for `days` days.
    pub fn days_from(now: OffsetDateTime, days: u32) -> Result<Self, CertError> {
        if days == 0 {
            return Err(CertError::BadValidity { days });
        }
        Ok(Self {
            not_before: now - Duration::hours(1),
            not_after: now + Duration::days(i64::from(days)),
        })
    }
}

/// Whom a certificate is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// A client (a service, a robot, a tool): it only presents its certificate when connecting.
    Client,
    /// A router: it listens (clients check `hosts` against the name they connect to) and
    /// connects to other routers of a mesh as a client.
    Router { hosts: Vec<String> },
}

/// One identity of a deployment: its name (the certificate's CN) and its role.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub name: String,
    pub role: Role,
}

impl Identity {
    pub fn client(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            role: Role::Client,
        }
    }

    pub fn router(name: impl Into<String>, hosts: Vec<String>) -> Self {
        Self {
            name: name.into(),
            role: Role::Router { hosts },
        }
    }
}

/// A certificate and its private key, both PEM.
#[derive(Clone)]
pub struct Issued {
    pub cert_pem: String,
    pub key_pem: String,
}

impl fmt::Debug for Issued {
    // The key is a secret: keep it out of logs and panic messages.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Issued")
            .field("cert_pem", &self.cert_pem)
            .field("key_pem", &"<redacted>")
            .finish()
    }
}

/// Checks that `name` can be a common name: short, printable, no characters that ACL files,
/// shells or file names would treat specially (the CLI names files after it).
pub fn check_name(name: &str) -> Result<(), CertError> {
    let ok = (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
        && !name.starts_with('.');
    if ok {
        Ok(())
    } else {
        Err(CertError::BadName { name: name.into() })
    }
}

fn san(host: &str) -> Result<SanType, CertError> {
    if let Ok(ip) = host.parse::<std::net::IpAddr>() {
        return Ok(SanType::IpAddress(ip));
    }
    let valid = !host.is_empty()
        && host.len() <= 253
        && host.split('.').all(|label| {
            !label.is_empty()
                && label.len() <= 63
                && label
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-')
                && !label.starts_with('-')
                && !label.ends_with('-')
        });
    if !valid {
        return Err(CertError::BadHost { host: host.into() });
    }
    host.to_owned()
        .try_into()
        .map(SanType::DnsName)
        .map_err(|_| CertError::BadHost { host: host.into() })
}

fn common_name(name: &str) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, name);
    dn
}

/// The CA: signs every identity's certificate; its certificate is the `root_ca_certificate`
/// of every router and client.
pub struct Authority {
    issuer: Issuer<'static, KeyPair>,
    cert_pem: String,
}

impl fmt::Debug for Authority {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Authority")
            .field("cert_pem", &self.cert_pem)
            .finish_non_exhaustive()
    }
}

impl Authority {
    /// A new CA named `name` (its certificate's CN), with a new key.
    pub fn new(name: &str, validity: Validity) -> Result<Self, CertError> {
        check_name(name)?;
        let key = KeyPair::generate().map_err(rcgen_err("the CA's key"))?;
        let mut params = CertificateParams::default();
        params.distinguished_name = common_name(name);
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        params.not_before = validity.not_before;
        params.not_after = validity.not_after;
        let cert = params
            .self_signed(&key)
            .map_err(rcgen_err("the CA's certificate"))?;
        Ok(Self {
            cert_pem: cert.pem(),
            issuer: Issuer::new(params, key),
        })
    }

    /// The CA made earlier, from its certificate and key (to issue certificates for identities
    /// added later, such as a new robot). Refuses a key that is not the certificate's, and a
    /// certificate that is not a CA's: either would issue certificates no one accepts.
    pub fn from_pem(cert_pem: &str, key_pem: &str) -> Result<Self, CertError> {
        let key = KeyPair::from_pem(key_pem).map_err(|e| CertError::BadCa {
            what: "key",
            reason: format!("not a PEM private key rcgen can sign with ({e})"),
        })?;
        let der = pem_der(cert_pem)?;
        let (_, x509) =
            x509_parser::parse_x509_certificate(&der).map_err(|e| CertError::BadCa {
                what: "certificate",
                reason: format!("not an X.509 certificate ({e})"),
            })?;
        if !x509.is_ca() {
            return Err(CertError::BadCa {
                what: "certificate",
                reason: "it is not a CA certificate (no basic constraints with CA:true)".into(),
            });
        }
        if x509.public_key().subject_public_key.data.as_ref() != key.public_key_raw() {
            return Err(CertError::BadCa {
                what: "key",
                reason: "it is not the key of the CA certificate given with it".into(),
            });
        }
        let issuer = Issuer::from_ca_cert_pem(cert_pem, key).map_err(|e| CertError::BadCa {
            what: "certificate",
            reason: e.to_string(),
        })?;
        Ok(Self {
            issuer,
            cert_pem: cert_pem.to_owned(),
        })
    }

    /// The CA's certificate (PEM): what every router and client trusts.
    pub fn cert_pem(&self) -> &str {
        &self.cert_pem
    }

    /// The CA's private key (PEM): keep it off the robots; it is needed only to issue more.
    pub fn key_pem(&self) -> String {
        self.issuer.key().serialize_pem()
    }

    /// A new key and a certificate for `who`, signed by this CA.
    pub fn issue(&self, who: &Identity, validity: Validity) -> Result<Issued, CertError> {
        check_name(&who.name)?;
        let mut params = CertificateParams::default();
        params.distinguished_name = common_name(&who.name);
        params.not_before = validity.not_before;
        params.not_after = validity.not_after;
        params.use_authority_key_identifier_extension = true;
        params.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
        if let Role::Router { hosts } = &who.role {
            if hosts.is_empty() {
                return Err(CertError::NoHosts {
                    name: who.name.clone(),
                });
            }
            params.subject_alt_names = hosts.iter().map(|h| san(h)).collect::<Result<_, _>>()?;
            params
                .extended_key_usages
                .push(ExtendedKeyUsagePurpose::ServerAuth);
        }
        let key = KeyPair::generate().map_err(rcgen_err(format!("{}'s key", who.name)))?;
        let cert = params
            .signed_by(&key, &self.issuer)
            .map_err(rcgen_err(format!("{}'s certificate", who.name)))?;
        Ok(Issued {
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
        })
    }
}

fn pem_der(cert_pem: &str) -> Result<Vec<u8>, CertError> {
    let (_, pem) =
        x509_parser::pem::parse_x509_pem(cert_pem.as_bytes()).map_err(|e| CertError::BadCa {
            what: "certificate",
            reason: format!("no PEM CERTIFICATE block ({e})"),
        })?;
    Ok(pem.contents)
}

#[cfg(test)]
mod tests {
    use super::*;
    use x509_parser::prelude::{parse_x509_certificate, GeneralName};

    fn validity() -> Validity {
        Validity::days_from(
            OffsetDateTime::from_unix_timestamp(1_800_000_000).unwrap(),
            30,
        )
        .unwrap()
    }

    fn parse(pem: &str) -> Vec<u8> {
        pem_der(pem).unwrap()
    }

    #[test]
    fn an_issued_certificate_names_its_identity_and_verifies_against_the_ca() {
        let ca = Authority::new("sarp-test-ca", validity()).unwrap();
        let r1 = ca.issue(&Identity::client("r1"), validity()).unwrap();
        let ca_der = parse(ca.cert_pem());
        let r1_der = parse(&r1.cert_pem);
        let (_, ca_x) = parse_x509_certificate(&ca_der).unwrap();
        let (_, r1_x) = parse_x509_certificate(&r1_der).unwrap();
        let cn: Vec<_> = r1_x
            .subject()
            .iter_common_name()
            .map(|a| a.as_str().unwrap())
            .collect();
        assert_eq!(cn, ["r1"]);
        assert_eq!(r1_x.issuer(), ca_x.subject());
        r1_x.verify_signature(Some(ca_x.public_key()))
            .expect("r1's certificate is signed by the CA");
        assert!(ca_x.is_ca() && !r1_x.is_ca());
        let eku = r1_x.extended_key_usage().unwrap().unwrap().value;
        assert!(eku.client_auth && !eku.server_auth);
        assert_eq!(
            r1_x.validity().not_after.timestamp(),
            validity().not_after.unix_timestamp()
        );
    }

    #[test]
    fn a_router_certificate_carries_its_hosts_and_serves() {
        let ca = Authority::new("ca", validity()).unwrap();
        let hosts = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
        let router = ca
            .issue(&Identity::router("router", hosts), validity())
            .unwrap();
        let der = parse(&router.cert_pem);
        let (_, x) = parse_x509_certificate(&der).unwrap();
        let names = &x
            .subject_alternative_name()
            .unwrap()
            .unwrap()
            .value
            .general_names;
        assert_eq!(names.len(), 2);
        assert!(names.contains(&GeneralName::DNSName("localhost")));
        assert!(names.contains(&GeneralName::IPAddress(&[127, 0, 0, 1])));
        let eku = x.extended_key_usage().unwrap().unwrap().value;
        assert!(eku.client_auth && eku.server_auth);
        let err = ca
            .issue(&Identity::router("router", vec![]), validity())
            .unwrap_err();
        assert!(matches!(err, CertError::NoHosts { .. }), "{err}");
        let err = ca
            .issue(
                &Identity::router("router", vec!["bad host".into()]),
                validity(),
            )
            .unwrap_err();
        assert!(err.to_string().contains("\"bad host\""), "{err}");
    }

    #[test]
    fn a_reloaded_ca_issues_what_the_first_one_verifies_and_a_foreign_ca_does_not() {
        let ca = Authority::new("ca", validity()).unwrap();
        let again = Authority::from_pem(ca.cert_pem(), &ca.key_pem()).unwrap();
        let r3 = again.issue(&Identity::client("r3"), validity()).unwrap();
        let other = Authority::new("ca", validity()).unwrap();
        let foreign = other.issue(&Identity::client("r3"), validity()).unwrap();
        let ca_der = parse(ca.cert_pem());
        let (_, ca_x) = parse_x509_certificate(&ca_der).unwrap();
        let r3_der = parse(&r3.cert_pem);
        let (_, r3_x) = parse_x509_certificate(&r3_der).unwrap();
        r3_x.verify_signature(Some(ca_x.public_key())).unwrap();
        let f_der = parse(&foreign.cert_pem);
        let (_, f_x) = parse_x509_certificate(&f_der).unwrap();
        assert!(
            f_x.verify_signature(Some(ca_x.public_key())).is_err(),
            "another CA of the same name must not verify"
        );
    }

    #[test]
    fn a_ca_is_refused_with_the_wrong_key_or_a_leaf_certificate() {
        let ca = Authority::new("ca", validity()).unwrap();
        let other = Authority::new("ca", validity()).unwrap();
        let err = Authority::from_pem(ca.cert_pem(), &other.key_pem()).unwrap_err();
        assert!(err.to_string().contains("not the key"), "{err}");
        let leaf = ca.issue(&Identity::client("r1"), validity()).unwrap();
        let err = Authority::from_pem(&leaf.cert_pem, &leaf.key_pem).unwrap_err();
        assert!(err.to_string().contains("not a CA"), "{err}");
        let err = Authority::from_pem("garbage", &ca.key_pem()).unwrap_err();
        assert!(err.to_string().contains("no PEM CERTIFICATE"), "{err}");
        let err = Authority::from_pem(ca.cert_pem(), "garbage").unwrap_err();
        assert!(err.to_string().contains("the CA key"), "{err}");
    }

    #[test]
    fn names_that_are_not_plain_common_names_are_refused() {
        for bad in [
            "",
            "r 1",
            "r1,CN=services",
            ".hidden",
            "a/b",
            &"x".repeat(65),
        ] {
            assert!(check_name(bad).is_err(), "{bad:?} accepted");
        }
        for good in ["r1", "graph-fusion", "robot_7.lab"] {
            check_name(good).unwrap();
        }
        assert!(Validity::days_from(OffsetDateTime::UNIX_EPOCH, 0).is_err());
        let issued = Issued {
            cert_pem: "c".into(),
            key_pem: "SECRET".into(),
        };
        assert!(!format!("{issued:?}").contains("SECRET"));
    }
}
