//! The certificates of a run's Zenoh links (docs/ZENOH.md, "Nobody gets in"): a CA and one
//! certificate per role, `plant` and `robot-<i>`, the role in the certificate's common name,
//! which the links' access control reads to let each identity do only its own job.
//!
//! [`make`] writes a directory of them (`cotransport certs`): `ca.pem` and `ca.key`, then
//! `<role>.pem` and `<role>.key` for every role. [`check`] reads one role's files back before
//! anything starts and refuses, naming the file and the fix, a missing or unreadable file, a
//! private key readable by others (as ssh refuses one), a certificate of another role, one not
//! signed by the directory's CA, one expired or not yet valid, and a key that is not the
//! certificate's.
//!
//! Keys are ECDSA P-256, made by rcgen; certificates are read back with x509-parser.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use time::{Duration, OffsetDateTime};
use x509_parser::prelude::{FromDer, X509Certificate};

/// The CA's certificate in a certificate directory.
pub const CA_CERT: &str = "ca.pem";
/// The CA's private key (needed only to make more certificates; no process reads it).
pub const CA_KEY: &str = "ca.key";
/// How long [`make`]'s certificates are valid by default [days].
pub const DEFAULT_VALID_DAYS: u32 = 365;
/// Every key's algorithm: ECDSA on P-256 with SHA-256. rcgen 0.14's default is P-384, which ring
/// computes without optimized code: with P-384 keys and key exchange a refused handshake cost
/// the plant's Zenoh acceptor 1.0 ms on the loop's core, with P-256 keys and X25519 0.37 ms
/// (docs/ZENOH.md, "A flood of handshakes").
pub const KEY_ALGORITHM: &rcgen::SignatureAlgorithm = &rcgen::PKCS_ECDSA_P256_SHA256;

/// What a certificate may do: the plant's bridge, or robot `i`'s controller (1-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The plant process (its Zenoh bridge).
    Plant,
    /// Robot `i`'s controller.
    Robot(usize),
}

impl Role {
    /// The common name in its certificate, and the stem of its files: `plant`, `robot-<i>`.
    pub fn name(self) -> String {
        match self {
            Role::Plant => "plant".into(),
            Role::Robot(i) => format!("robot-{i}"),
        }
    }

    /// The certificate's file in `dir`.
    pub fn cert_path(self, dir: &Path) -> PathBuf {
        dir.join(format!("{}.pem", self.name()))
    }

    /// The private key's file in `dir`.
    pub fn key_path(self, dir: &Path) -> PathBuf {
        dir.join(format!("{}.key", self.name()))
    }
}

/// What went wrong with a certificate directory; each says which file and how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    /// A file could not be read or written.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said, with the fix.
        cause: String,
    },
    /// A directory that already holds a CA is not overwritten.
    #[error("{path} exists: `cotransport certs` does not overwrite a CA; remove the directory or pick another --out")]
    Exists {
        /// The CA certificate found.
        path: PathBuf,
    },
    /// A private key readable or writable by others.
    #[error("{path}: private key permissions {mode:04o} are too open (readable by others); run `chmod 600 {path}`")]
    KeyTooOpen {
        /// The key file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// A file that is not the PEM it should be.
    #[error("{path}: not a PEM {what} ({cause}); make the directory again with `cotransport certs`")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// What it should hold.
        what: &'static str,
        /// The parser's words.
        cause: String,
    },
    /// A certificate whose common name is another role's.
    #[error("{path} is the certificate of '{found}', not of '{expected}'; use {expected}.pem and {expected}.key")]
    WrongRole {
        /// The certificate.
        path: PathBuf,
        /// The common name it carries.
        found: String,
        /// The role it was loaded for.
        expected: String,
    },
    /// A certificate not signed by the directory's CA.
    #[error(
        "{path} is not signed by the CA in {ca}; copy the CA that made it, or make both with one `cotransport certs`"
    )]
    WrongCa {
        /// The certificate.
        path: PathBuf,
        /// The CA it was checked against.
        ca: PathBuf,
    },
    /// A certificate outside its validity period.
    #[error("{path} is valid from {not_before} to {not_after}, not now ({now}); make new certificates with `cotransport certs`")]
    NotValidNow {
        /// The certificate.
        path: PathBuf,
        /// Start of validity.
        not_before: String,
        /// End of validity.
        not_after: String,
        /// The time checked.
        now: String,
    },
    /// A certificate valid now that ends before the run it is for would.
    #[error("{path} expires at {not_after}, before this run ends (about {run_end}): Zenoh would close its links then; make new certificates with `cotransport certs` (--days)")]
    ExpiresDuringRun {
        /// The certificate.
        path: PathBuf,
        /// End of validity.
        not_after: String,
        /// When the run would end.
        run_end: String,
    },
    /// A private key that is not the certificate's.
    #[error("{key} is not the private key of {cert}; use the key made with it")]
    KeyMismatch {
        /// The certificate.
        cert: PathBuf,
        /// The key.
        key: PathBuf,
    },
    /// The certificate library refused (an invalid host name, say).
    #[error("making the certificates: {0}")]
    Make(String),
}

/// One role's files, checked ([`check`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RoleFiles {
    /// The CA's certificate (the trust anchor of every link).
    pub ca: PathBuf,
    /// The role's certificate.
    pub cert: PathBuf,
    /// The role's private key (permissions 0600 or tighter).
    pub key: PathBuf,
}

/// What [`make`] makes.
#[derive(Clone, Debug, PartialEq)]
pub struct MakeOptions {
    /// Robots: certificates `robot-1` … `robot-<robots>`.
    pub robots: usize,
    /// Host names and addresses the certificates are valid for (subject alternative names; a
    /// link checks the one it connects to), beside `localhost` and `127.0.0.1`.
    pub hosts: Vec<String>,
    /// Start of validity.
    pub not_before: OffsetDateTime,
    /// End of validity.
    pub not_after: OffsetDateTime,
}

impl MakeOptions {
    /// Certificates for `robots` robots and `hosts`, valid from a minute ago for `days` days.
    pub fn valid_for_days(robots: usize, hosts: Vec<String>, days: u32) -> Self {
        let now = OffsetDateTime::now_utc();
        Self { robots, hosts, not_before: now - Duration::minutes(1), not_after: now + Duration::days(i64::from(days)) }
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> CertError + '_ {
    move |e| CertError::Io { path: path.to_path_buf(), cause: e.to_string() }
}

fn make_err(e: rcgen::Error) -> CertError {
    CertError::Make(e.to_string())
}

/// Writes `text` to `path`, created with permissions `mode` (never widened by the umask, never
/// narrowed: an existing file is replaced).
fn write_file(path: &Path, text: &str, mode: u32) -> Result<(), CertError> {
    let _ = fs::remove_file(path);
    let mut f = OpenOptions::new().write(true).create_new(true).mode(mode).open(path).map_err(io(path))?;
    f.write_all(text.as_bytes()).map_err(io(path))?;
    fs::set_permissions(path, fs::Permissions::from_mode(mode)).map_err(io(path))
}

/// A certificate's parameters: its common name (`None`: none), the hosts, both TLS purposes (a
/// Zenoh peer both listens and connects).
fn leaf_params(common_name: Option<&str>, opts: &MakeOptions) -> Result<CertificateParams, CertError> {
    let mut names = vec!["localhost".to_string(), "127.0.0.1".to_string()];
    names.extend(opts.hosts.iter().filter(|h| !names.contains(h)).cloned().collect::<Vec<_>>());
    let mut p = CertificateParams::new(names).map_err(make_err)?;
    p.distinguished_name = DistinguishedName::new();
    if let Some(cn) = common_name {
        p.distinguished_name.push(DnType::CommonName, cn);
    }
    p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    (p.not_before, p.not_after) = (opts.not_before, opts.not_after);
    Ok(p)
}

/// Makes a CA and one certificate per role (`plant`, `robot-1` … `robot-<n>`) in `dir`
/// (created 0700 if missing): certificates 0644, private keys 0600. Refuses a directory that
/// already holds a CA. Returns the files written.
pub fn make(dir: &Path, opts: &MakeOptions) -> Result<Vec<PathBuf>, CertError> {
    let ca_path = dir.join(CA_CERT);
    if ca_path.exists() {
        return Err(CertError::Exists { path: ca_path });
    }
    if !dir.exists() {
        fs::create_dir_all(dir).map_err(io(dir))?;
        fs::set_permissions(dir, fs::Permissions::from_mode(0o700)).map_err(io(dir))?;
    }
    let ca_key = KeyPair::generate_for(KEY_ALGORITHM).map_err(make_err)?;
    let mut ca = CertificateParams::default();
    ca.distinguished_name.push(DnType::CommonName, "cotransport CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    (ca.not_before, ca.not_after) = (opts.not_before, opts.not_after);
    let ca_cert = ca.self_signed(&ca_key).map_err(make_err)?;
    let mut written = Vec::new();
    write_file(&dir.join(CA_KEY), &ca_key.serialize_pem(), 0o600)?;
    write_file(&ca_path, &ca_cert.pem(), 0o644)?;
    written.extend([ca_path.clone(), dir.join(CA_KEY)]);
    let issuer = Issuer::new(ca, ca_key);
    let roles = std::iter::once(Role::Plant).chain((1..=opts.robots).map(Role::Robot));
    for role in roles {
        written.extend(write_leaf(dir, &issuer, Some(&role.name()), &role.name(), opts)?);
    }
    Ok(written)
}

/// Makes one certificate and its key, signed by `issuer`, as `<stem>.pem` (0644) and
/// `<stem>.key` (0600) in `dir`.
fn write_leaf(
    dir: &Path,
    issuer: &Issuer<'_, KeyPair>,
    common_name: Option<&str>,
    stem: &str,
    opts: &MakeOptions,
) -> Result<[PathBuf; 2], CertError> {
    let key = KeyPair::generate_for(KEY_ALGORITHM).map_err(make_err)?;
    let cert = leaf_params(common_name, opts)?.signed_by(&key, issuer).map_err(make_err)?;
    let (cert_path, key_path) = (dir.join(format!("{stem}.pem")), dir.join(format!("{stem}.key")));
    write_file(&key_path, &key.serialize_pem(), 0o600)?;
    write_file(&cert_path, &cert.pem(), 0o644)?;
    Ok([cert_path, key_path])
}

/// Issues one more certificate from the CA in `dir` (its `ca.pem` and `ca.key`), with
/// `common_name` (`None`: a certificate that names no identity, which access control must
/// refuse), as `<stem>.pem` and `<stem>.key` there. Returns the files written.
pub fn issue(dir: &Path, common_name: Option<&str>, stem: &str, opts: &MakeOptions) -> Result<[PathBuf; 2], CertError> {
    let (ca_path, key_path) = (dir.join(CA_CERT), dir.join(CA_KEY));
    check_key_permissions(&key_path)?;
    let unreadable = |path: &Path, what| {
        let path = path.to_path_buf();
        move |e: rcgen::Error| CertError::Unreadable { path, what, cause: e.to_string() }
    };
    let ca_key = KeyPair::from_pem(&fs::read_to_string(&key_path).map_err(io(&key_path))?)
        .map_err(unreadable(&key_path, "private key"))?;
    let issuer = Issuer::from_ca_cert_pem(&fs::read_to_string(&ca_path).map_err(io(&ca_path))?, ca_key)
        .map_err(unreadable(&ca_path, "certificate"))?;
    write_leaf(dir, &issuer, common_name, stem, opts)
}

/// Adds the roles among `plant`, `robot-1` … `robot-<opts.robots>` that have no certificate in
/// `dir` yet, issued by the CA there (a robot joins a team without new certificates for the
/// others); the roles that have one are left as they are. The new certificates end no later
/// than the CA does. Returns the files written (none when every role has one).
pub fn add(dir: &Path, opts: &MakeOptions) -> Result<Vec<PathBuf>, CertError> {
    let ca_path = dir.join(CA_CERT);
    let ca_der = pem_der(&ca_path, "certificate")?;
    let now = OffsetDateTime::now_utc();
    let ca_end = valid_during(&ca_path, &parse_cert(&ca_path, &ca_der)?, now, now)?;
    let opts = MakeOptions { not_after: opts.not_after.min(ca_end), ..opts.clone() };
    let roles: Vec<Role> = std::iter::once(Role::Plant).chain((1..=opts.robots).map(Role::Robot)).collect();
    // A role with one of its two files is broken, not complete: say so rather than skip it.
    for role in &roles {
        let (cert, key) = (role.cert_path(dir), role.key_path(dir));
        if cert.exists() != key.exists() {
            let (missing, present) = if cert.exists() { (key, cert) } else { (cert, key) };
            let cause =
                format!("missing beside {} (restore it, or remove {0} to issue the role anew)", present.display());
            return Err(CertError::Io { path: missing, cause });
        }
    }
    let mut written = Vec::new();
    for role in roles {
        if !role.cert_path(dir).exists() {
            written.extend(issue(dir, Some(&role.name()), &role.name(), &opts)?);
        }
    }
    Ok(written)
}

/// A PEM file's first block's DER bytes.
fn pem_der(path: &Path, what: &'static str) -> Result<Vec<u8>, CertError> {
    let text = fs::read(path).map_err(io(path))?;
    let (_, pem) = x509_parser::pem::parse_x509_pem(&text).map_err(|e| CertError::Unreadable {
        path: path.to_path_buf(),
        what,
        cause: e.to_string(),
    })?;
    Ok(pem.contents)
}

fn parse_cert<'a>(path: &Path, der: &'a [u8]) -> Result<X509Certificate<'a>, CertError> {
    X509Certificate::from_der(der).map(|(_, c)| c).map_err(|e| CertError::Unreadable {
        path: path.to_path_buf(),
        what: "certificate",
        cause: e.to_string(),
    })
}

/// Refuses a private key that anyone but its owner may read or write (as ssh does).
pub fn check_key_permissions(path: &Path) -> Result<(), CertError> {
    let mode = fs::metadata(path).map_err(io(path))?.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(CertError::KeyTooOpen { path: path.to_path_buf(), mode });
    }
    Ok(())
}

/// The common name of the certificate at `path`, if it has one.
fn common_name(cert: &X509Certificate<'_>) -> Option<String> {
    cert.subject().iter_common_name().next().and_then(|cn| cn.as_str().ok()).map(str::to_string)
}

/// Checks `role`'s files in `dir` (`ca.pem`, `<role>.pem`, `<role>.key`) at time `now`: each
/// readable, the key 0600 or tighter and the certificate's, the certificate of `role`, signed
/// by the CA and valid now. The first problem found is the error.
pub fn check_at(dir: &Path, role: Role, now: OffsetDateTime) -> Result<RoleFiles, CertError> {
    check_during(dir, role, now, now)
}

/// [`check_at`] `now`, and that the CA's and the role's certificates are still valid at
/// `run_end` (a run's links must not close halfway: Zenoh closes a link whose certificate
/// expires).
pub fn check_during(
    dir: &Path,
    role: Role,
    now: OffsetDateTime,
    run_end: OffsetDateTime,
) -> Result<RoleFiles, CertError> {
    let files = RoleFiles { ca: dir.join(CA_CERT), cert: role.cert_path(dir), key: role.key_path(dir) };
    let ca_der = pem_der(&files.ca, "certificate")?;
    let ca = parse_cert(&files.ca, &ca_der)?;
    let cert_der = pem_der(&files.cert, "certificate")?;
    let cert = parse_cert(&files.cert, &cert_der)?;
    check_key_permissions(&files.key)?;
    let key_text = fs::read_to_string(&files.key).map_err(io(&files.key))?;
    let key = KeyPair::from_pem(&key_text).map_err(|e| CertError::Unreadable {
        path: files.key.clone(),
        what: "private key",
        cause: e.to_string(),
    })?;
    let found = common_name(&cert).unwrap_or_default();
    if found != role.name() {
        return Err(CertError::WrongRole { path: files.cert.clone(), found, expected: role.name() });
    }
    if cert.verify_signature(Some(ca.public_key())).is_err() || cert.issuer() != ca.subject() {
        return Err(CertError::WrongCa { path: files.cert.clone(), ca: files.ca.clone() });
    }
    valid_during(&files.ca, &ca, now, run_end)?;
    valid_during(&files.cert, &cert, now, run_end)?;
    if key.public_key_raw() != cert.public_key().subject_public_key.data.as_ref() {
        return Err(CertError::KeyMismatch { cert: files.cert.clone(), key: files.key.clone() });
    }
    Ok(files)
}

/// Checks that the certificate `c` (read from `path`) is valid at `now` and still at
/// `run_end`; returns the end of its validity.
fn valid_during(
    path: &Path,
    c: &X509Certificate<'_>,
    now: OffsetDateTime,
    run_end: OffsetDateTime,
) -> Result<OffsetDateTime, CertError> {
    let v = c.validity();
    let (from, to) = (v.not_before.to_datetime(), v.not_after.to_datetime());
    if now < from || now > to {
        return Err(CertError::NotValidNow {
            path: path.to_path_buf(),
            not_before: from.to_string(),
            not_after: to.to_string(),
            now: now.to_string(),
        });
    }
    if run_end > to {
        return Err(CertError::ExpiresDuringRun {
            path: path.to_path_buf(),
            not_after: to.to_string(),
            run_end: run_end.to_string(),
        });
    }
    Ok(to)
}

/// [`check_at`] now.
pub fn check(dir: &Path, role: Role) -> Result<RoleFiles, CertError> {
    check_at(dir, role, OffsetDateTime::now_utc())
}

/// Longest run [`check_for_run`] looks ahead for [s]: 1 000 years, past any certificate's end
/// (a longer `--duration` is checked as this long instead of overflowing the date).
pub const LONGEST_RUN_S: f64 = 1000.0 * 365.25 * 86_400.0;

/// [`check_during`] a run of `seconds` that starts now.
pub fn check_for_run(dir: &Path, role: Role, seconds: f64) -> Result<RoleFiles, CertError> {
    let now = OffsetDateTime::now_utc();
    let ahead = Duration::seconds_f64(seconds.clamp(0.0, LONGEST_RUN_S));
    check_during(dir, role, now, now.checked_add(ahead).unwrap_or(now + Duration::days(365 * 1000)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn made(robots: usize) -> (tempfile::TempDir, PathBuf) {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path().join("certs");
        make(&dir, &MakeOptions::valid_for_days(robots, vec!["10.0.0.1".into(), "plant.lab".into()], 30)).unwrap();
        (t, dir)
    }

    #[test]
    fn every_role_made_checks_and_keys_are_private() {
        let (_t, dir) = made(3);
        for role in [Role::Plant, Role::Robot(1), Role::Robot(2), Role::Robot(3)] {
            let files = check(&dir, role).unwrap();
            assert_eq!(fs::metadata(&files.key).unwrap().permissions().mode() & 0o777, 0o600);
            assert_eq!(fs::metadata(&files.cert).unwrap().permissions().mode() & 0o777, 0o644);
        }
        assert_eq!(fs::metadata(dir.join(CA_KEY)).unwrap().permissions().mode() & 0o777, 0o600);
        assert_eq!(fs::metadata(&dir).unwrap().permissions().mode() & 0o777, 0o700);
        assert!(!Role::Robot(4).cert_path(&dir).exists());
        assert!(matches!(make(&dir, &MakeOptions::valid_for_days(1, vec![], 1)), Err(CertError::Exists { .. })));
        // One more from the same CA checks as its role; one naming no one checks as nobody's.
        issue(&dir, Some("robot-4"), "robot-4", &MakeOptions::valid_for_days(0, vec![], 1)).unwrap();
        check(&dir, Role::Robot(4)).unwrap();
        issue(&dir, None, "robot-5", &MakeOptions::valid_for_days(0, vec![], 1)).unwrap();
        let e = check(&dir, Role::Robot(5)).unwrap_err();
        assert!(matches!(&e, CertError::WrongRole { found, .. } if found.is_empty()), "{e}");
    }

    #[test]
    fn add_issues_only_the_missing_roles_and_a_run_longer_than_a_certificate_is_refused() {
        let (_t, dir) = made(2);
        let before = fs::read(Role::Robot(1).cert_path(&dir)).unwrap();
        let long = MakeOptions::valid_for_days(4, vec![], 3650);
        let written = add(&dir, &long).unwrap();
        assert_eq!(
            written,
            [Role::Robot(3), Role::Robot(4)]
                .iter()
                .flat_map(|r| [r.cert_path(&dir), r.key_path(&dir)])
                .collect::<Vec<_>>()
        );
        assert_eq!(fs::read(Role::Robot(1).cert_path(&dir)).unwrap(), before, "an existing role is kept");
        assert!(add(&dir, &long).unwrap().is_empty());
        check(&dir, Role::Robot(4)).unwrap();
        // The CA ends in 30 days: so does robot 4's, although 3650 were asked.
        let month = 30.0 * 86_400.0;
        check_for_run(&dir, Role::Robot(4), month - 3600.0).unwrap();
        let e = check_for_run(&dir, Role::Robot(4), month + 3600.0).unwrap_err();
        assert!(matches!(&e, CertError::ExpiresDuringRun { .. }), "{e}");
        assert!(e.to_string().contains("before this run ends"), "{e}");
        // A role with only one of its files is an error naming the missing one.
        fs::remove_file(Role::Robot(2).key_path(&dir)).unwrap();
        let e = add(&dir, &long).unwrap_err();
        assert!(e.to_string().contains("robot-2.key"), "{e}");
        // A run longer than any date is checked, not a panic.
        assert!(matches!(check_for_run(&dir, Role::Robot(1), 1e300), Err(CertError::ExpiresDuringRun { .. })));
        // No CA: nothing to add from.
        let empty = dir.parent().unwrap().join("empty");
        fs::create_dir(&empty).unwrap();
        assert!(matches!(add(&empty, &long), Err(CertError::Io { .. })));
    }

    #[test]
    fn every_bad_directory_is_refused_naming_the_file() {
        let (_t, dir) = made(3);
        // Another robot's certificate and key in robot 2's place.
        fs::copy(Role::Robot(3).cert_path(&dir), Role::Robot(2).cert_path(&dir)).unwrap();
        fs::copy(Role::Robot(3).key_path(&dir), Role::Robot(2).key_path(&dir)).unwrap();
        let e = check(&dir, Role::Robot(2)).unwrap_err();
        assert!(matches!(&e, CertError::WrongRole { found, .. } if found == "robot-3"), "{e}");
        assert!(e.to_string().contains("robot-2.pem"), "{e}");
        // A key anyone may read.
        fs::set_permissions(Role::Robot(1).key_path(&dir), fs::Permissions::from_mode(0o644)).unwrap();
        let e = check(&dir, Role::Robot(1)).unwrap_err();
        assert!(matches!(e, CertError::KeyTooOpen { mode: 0o644, .. }), "{e}");
        assert!(e.to_string().contains("chmod 600"), "{e}");
        // Another CA's certificate.
        let (_u, other) = made(3);
        fs::copy(other.join(CA_CERT), dir.join(CA_CERT)).unwrap();
        let e = check(&dir, Role::Plant).unwrap_err();
        assert!(matches!(e, CertError::WrongCa { .. }), "{e}");
        // Expired, and not yet valid.
        let (_v, fresh) = made(1);
        let later = OffsetDateTime::now_utc() + Duration::days(31);
        assert!(matches!(check_at(&fresh, Role::Plant, later), Err(CertError::NotValidNow { .. })));
        let earlier = OffsetDateTime::now_utc() - Duration::days(1);
        assert!(matches!(check_at(&fresh, Role::Plant, earlier), Err(CertError::NotValidNow { .. })));
        // Another certificate's key (robot 1's, with the right permissions).
        fs::copy(Role::Robot(1).key_path(&fresh), Role::Plant.key_path(&fresh)).unwrap();
        let e = check(&fresh, Role::Plant).unwrap_err();
        assert!(matches!(e, CertError::KeyMismatch { .. }), "{e}");
        // Missing, and not PEM.
        fs::remove_file(Role::Robot(1).cert_path(&fresh)).unwrap();
        let e = check(&fresh, Role::Robot(1)).unwrap_err();
        assert!(matches!(e, CertError::Io { .. }) && e.to_string().contains("robot-1.pem"), "{e}");
        fs::write(fresh.join(CA_CERT), "not a certificate").unwrap();
        assert!(matches!(check(&fresh, Role::Plant), Err(CertError::Unreadable { .. })));
    }
}
