//! DDS Security (SROS2) as rcl sets it up: reads ROS 2's switches (`ROS_SECURITY_ENABLE`,
//! `ROS_SECURITY_STRATEGY`, `ROS_SECURITY_KEYSTORE`, `ROS_SECURITY_ENCLAVE_OVERRIDE` and the
//! `--ros-args -e/--enclave` argument), finds the enclave's six files in the keystore, and says
//! whether a participant is secured, unsecured, or must not start. Pure: the environment comes in
//! as a function, the files are only looked at.
//!
//! The meanings are rcl's (`rcl/src/rcl/security.c`, `rmw_dds_common/src/security.cpp`):
//! security is on only when `ROS_SECURITY_ENABLE` is exactly `true`; the strategy is Enforce only
//! when `ROS_SECURITY_STRATEGY` is exactly `Enforce`, else Permissive; the enclave is
//! `ROS_SECURITY_ENCLAVE_OVERRIDE` if set, else `--enclave`, else the root enclave `/`; its
//! directory is `$ROS_SECURITY_KEYSTORE/enclaves/<enclave>`. Enforce with a missing keystore,
//! enclave directory or file is an error; Permissive then runs unsecured, with a warning.

use std::path::{Path, PathBuf};

use thiserror::Error;

/// What the security settings decide for a process's participant.
#[derive(Debug, Clone, PartialEq)]
pub enum Security {
    /// `ROS_SECURITY_ENABLE` is not `true`: an ordinary participant.
    Off,
    /// A secured participant with this enclave's files.
    Enclave(Enclave),
    /// Permissive strategy and the enclave cannot be used: unsecured, and this says why.
    Unsecured { warning: String },
}

/// How rcl treats an enclave it cannot use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// A missing or invalid enclave is an error (`ROS_SECURITY_STRATEGY=Enforce`).
    Enforce,
    /// A missing or invalid enclave means an unsecured participant (anything else).
    Permissive,
}

/// An enclave of a keystore: its name and its directory, holding the files SROS2 names.
#[derive(Debug, Clone, PartialEq)]
pub struct Enclave {
    pub name: String,
    pub dir: PathBuf,
    pub strategy: Strategy,
}

/// The files an enclave directory must hold (rmw_dds_common's names).
pub const ENCLAVE_FILES: [&str; 6] =
    ["identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"];

/// Why a secured participant cannot start under the Enforce strategy.
#[derive(Debug, Error, PartialEq)]
pub enum SecurityError {
    #[error("ROS_SECURITY_ENABLE=true and ROS_SECURITY_STRATEGY=Enforce, but ROS_SECURITY_KEYSTORE is not set: set it to a keystore directory (launch_scripts/keystore.sh makes one)")]
    NoKeystore,
    #[error("ROS_SECURITY_KEYSTORE={}: not a directory", .0.display())]
    KeystoreMissing(PathBuf),
    #[error("enclave `{enclave}` is not a fully qualified name (such as /nash/player_1){from}")]
    BadEnclaveName { enclave: String, from: &'static str },
    #[error("enclave `{enclave}`: no directory {} in the keystore (make it with launch_scripts/keystore.sh; give the enclave with --ros-args -e /nash/player_1 or ROS_SECURITY_ENCLAVE_OVERRIDE)", .dir.display())]
    EnclaveMissing { enclave: String, dir: PathBuf },
    #[error("enclave `{enclave}`: {} is missing or unreadable (an SROS2 enclave holds {})", .file.display(), ENCLAVE_FILES.join(", "))]
    FileMissing { enclave: String, file: PathBuf },
    #[error("enclave `{enclave}` ({}): the secured DDS participant could not be created: {why}", .dir.display())]
    Invalid { enclave: String, dir: PathBuf, why: String },
}

impl Security {
    /// Decides from the environment (`env`, as `std::env::var` gives it) and the `--enclave`
    /// argument, as rcl does. Errors only under the Enforce strategy.
    pub fn from_env(
        env: impl Fn(&str) -> Option<String>,
        enclave_arg: Option<&str>,
    ) -> Result<Security, SecurityError> {
        if env("ROS_SECURITY_ENABLE").as_deref() != Some("true") {
            return Ok(Security::Off);
        }
        let strategy = if env("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce") {
            Strategy::Enforce
        } else {
            Strategy::Permissive
        };
        match find_enclave(&env, enclave_arg, strategy) {
            Ok(e) => Ok(Security::Enclave(e)),
            Err(e) if strategy == Strategy::Enforce => Err(e),
            Err(e) => Ok(Security::Unsecured { warning: Self::fallback_warning(&e) }),
        }
    }

    /// Decides from the process's own environment.
    pub fn from_process_env(enclave_arg: Option<&str>) -> Result<Security, SecurityError> {
        Security::from_env(|k| std::env::var(k).ok(), enclave_arg)
    }

    /// The warning a Permissive participant gives when it falls back to no security.
    pub fn fallback_warning(e: &SecurityError) -> String {
        format!("DDS Security is not used (ROS_SECURITY_STRATEGY is Permissive): {e}; this participant runs UNSECURED")
    }

    /// The enclave, when the participant is to be secured.
    pub fn enclave(&self) -> Option<&Enclave> {
        match self {
            Security::Enclave(e) => Some(e),
            _ => None,
        }
    }
}

fn find_enclave(
    env: &impl Fn(&str) -> Option<String>,
    enclave_arg: Option<&str>,
    strategy: Strategy,
) -> Result<Enclave, SecurityError> {
    let keystore = env("ROS_SECURITY_KEYSTORE").filter(|k| !k.is_empty()).ok_or(SecurityError::NoKeystore)?;
    let keystore = PathBuf::from(keystore);
    if !keystore.is_dir() {
        return Err(SecurityError::KeystoreMissing(keystore));
    }
    let (name, from) = match env("ROS_SECURITY_ENCLAVE_OVERRIDE").filter(|e| !e.is_empty()) {
        Some(e) => (e, " (from ROS_SECURITY_ENCLAVE_OVERRIDE)"),
        None => (enclave_arg.unwrap_or("/").to_string(), ""),
    };
    if !valid_enclave_name(&name) {
        return Err(SecurityError::BadEnclaveName { enclave: name, from });
    }
    let dir = enclave_dir(&keystore, &name);
    if !dir.is_dir() {
        return Err(SecurityError::EnclaveMissing { enclave: name, dir });
    }
    for f in ENCLAVE_FILES {
        let file = dir.join(f);
        if std::fs::File::open(&file).is_err() {
            return Err(SecurityError::FileMissing { enclave: name, file });
        }
    }
    Ok(Enclave { name, dir, strategy })
}

/// `$keystore/enclaves/<enclave without its leading />`.
pub fn enclave_dir(keystore: &Path, enclave: &str) -> PathBuf {
    let mut d = keystore.join("enclaves");
    for part in enclave.split('/').filter(|p| !p.is_empty()) {
        d.push(part);
    }
    d
}

/// An enclave name is absolute, and its tokens are ROS name tokens (no `..`, no empty token).
pub fn valid_enclave_name(e: &str) -> bool {
    e == "/"
        || (e.starts_with('/')
            && e[1..].split('/').all(|t| {
                !t.is_empty()
                    && t.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                    && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn keystore(enclaves: &[&str], files: bool) -> PathBuf {
        let d = std::env::temp_dir().join(format!("nash-sec-{}-{}", std::process::id(), rand_suffix()));
        for e in enclaves {
            let dir = enclave_dir(&d, e);
            std::fs::create_dir_all(&dir).unwrap();
            if files {
                for f in ENCLAVE_FILES {
                    std::fs::write(dir.join(f), "x").unwrap();
                }
            }
        }
        std::fs::create_dir_all(d.join("enclaves")).unwrap();
        d
    }

    fn rand_suffix() -> u64 {
        use std::sync::atomic::{AtomicU64, Ordering};
        static N: AtomicU64 = AtomicU64::new(0);
        N.fetch_add(1, Ordering::Relaxed)
    }

    fn decide(vars: &[(&str, &str)], arg: Option<&str>) -> Result<Security, SecurityError> {
        let m: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Security::from_env(|k| m.get(k).cloned(), arg)
    }

    #[test]
    fn off_unless_enable_is_exactly_true() {
        assert_eq!(decide(&[], None), Ok(Security::Off));
        assert_eq!(
            decide(&[("ROS_SECURITY_ENABLE", "1"), ("ROS_SECURITY_STRATEGY", "Enforce")], None),
            Ok(Security::Off)
        );
        assert_eq!(decide(&[("ROS_SECURITY_ENABLE", "True")], None), Ok(Security::Off));
    }

    #[test]
    fn the_enclave_comes_from_the_override_then_the_argument() {
        let ks = keystore(&["/nash/player_1", "/nash/player_2"], true);
        let k = ks.to_str().unwrap();
        let on = [("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", k)];
        let s = decide(&on, Some("/nash/player_1")).unwrap();
        assert_eq!(s.enclave().unwrap().dir, ks.join("enclaves/nash/player_1"));
        assert_eq!(s.enclave().unwrap().strategy, Strategy::Enforce);
        let mut over = on.to_vec();
        over.push(("ROS_SECURITY_ENCLAVE_OVERRIDE", "/nash/player_2"));
        assert_eq!(decide(&over, Some("/nash/player_1")).unwrap().enclave().unwrap().name, "/nash/player_2");
    }

    #[test]
    fn enforce_refuses_what_permissive_runs_unsecured() {
        let ks = keystore(&["/nash/player_1"], false);
        let k = ks.to_str().unwrap();
        let enforce =
            [("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", k)];
        let permissive = [("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_KEYSTORE", k)];
        // Files missing from the enclave, the enclave missing, the root enclave by default.
        let cases: [(Option<&str>, &str); 3] =
            [(Some("/nash/player_1"), "key.pem"), (Some("/nash/player_9"), "no directory"), (None, "cert.pem")];
        for (arg, what) in cases {
            let e = decide(&enforce, arg).unwrap_err();
            assert!(e.to_string().contains(what) || e.to_string().contains("identity_ca"), "{arg:?}: {e}");
            match decide(&permissive, arg).unwrap() {
                Security::Unsecured { warning } => assert!(warning.contains("UNSECURED"), "{warning}"),
                s => panic!("{arg:?}: {s:?}"),
            }
        }
        assert_eq!(decide(&enforce[..2], None), Err(SecurityError::NoKeystore));
        let gone = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
            ("ROS_SECURITY_KEYSTORE", "/nonexistent"),
        ];
        assert!(matches!(decide(&gone, None), Err(SecurityError::KeystoreMissing(_))));
        let bad = decide(&enforce, Some("/nash/../x")).unwrap_err();
        assert!(matches!(bad, SecurityError::BadEnclaveName { .. }), "{bad}");
    }
}
