//! Service configuration: defaults, then a TOML file, then `LAYUP_*` environment variables, then
//! command-line flags (each later source wins). Validated once into a [`Config`].

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::Deserialize;

use super::auth::{Role, TokenConfig};

/// TLS certificate chain and private key (PEM files), used by both listeners.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// Everything `layup serve` can be told. Durations are seconds, sizes bytes.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// REST listener (default 127.0.0.1:8080; port 0 picks a free port).
    pub http: SocketAddr,
    /// gRPC listener (default 127.0.0.1:50051).
    pub grpc: SocketAddr,
    /// Database URL (default `sqlite://layup.db`, created when missing).
    pub db: String,
    /// Planning workers: jobs planned at once (default: the number of cores).
    pub workers: usize,
    /// Largest accepted request body, bytes (default 64 MiB).
    pub body_limit_bytes: usize,
    /// Largest mold mesh, triangles (default 2,000,000).
    pub max_mold_triangles: usize,
    /// A worker's lease on a running job, s (default 30): a job whose worker died is claimed
    /// again this long after its last heartbeat.
    pub lease_s: f64,
    /// Heartbeat (lease renewal, progress write, cancellation check) period, s (default 1).
    pub heartbeat_s: f64,
    /// How often an idle worker looks for work, s (default 0.5; a submit wakes it at once).
    pub poll_s: f64,
    /// Attempts per job before it fails (default 3): a planning attempt that failed with an
    /// error that may pass (not a killed server: see `max_lease_expiries`).
    pub max_attempts: u32,
    /// How often a job's worker may die with the process (`kill -9`, power loss: its lease
    /// expires) before the job fails instead of being claimed again (default 20): a killed
    /// server costs the job no attempt, but a job that brings the server down itself (e.g. out
    /// of memory) must not do so forever.
    pub max_lease_expiries: u32,
    /// Retry backoff: base · 2^(attempt−1), capped, s (defaults 2 and 300); also the wait
    /// before a job whose worker died on this host is claimed again after its second and later
    /// deaths (none after the first; never longer than the lease).
    pub backoff_base_s: f64,
    pub backoff_max_s: f64,
    /// Bearer tokens and their roles. With none, both listeners bind loopback only.
    pub tokens: Vec<TokenConfig>,
    /// TLS for both listeners (optional).
    pub tls: Option<TlsConfig>,
    /// Most points per monitoring observation over all its clouds (default 5,000,000).
    pub monitor_max_points: usize,
    /// Scheduling niceness of the planning threads, 0–19 (default 10): planning yields the
    /// cores to monitoring decisions and API requests when they compete (Linux).
    pub planner_nice: i32,
    /// Directory that `mold.file` paths in submitted jobs are resolved in (default: none, and
    /// jobs must reference an uploaded mold or give it inline).
    pub mold_dir: Option<PathBuf>,
    /// Planning time budget for every job, s (default none): a job's own `search.time_limit`
    /// counts when it is shorter. When it runs out, the job ends with the cheapest plan through
    /// the states shown feasible (`optimal: false`) or fails with `time_limit`.
    pub max_planning_s: Option<f64>,
    /// Automatic retention, s (default none: nothing is deleted unless asked): a finished job
    /// whose plan nobody has used for this long — finished this long ago, no observation judged
    /// or refused since — is deleted with its plan, decisions and executions; a batch
    /// goes when all of its jobs would (with them). Checked every tenth of it, at most hourly.
    pub retain_finished_s: Option<f64>,
    /// Log filter (tracing `EnvFilter` syntax, default `info`).
    pub log: String,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            http: "127.0.0.1:8080".parse().expect("address"),
            grpc: "127.0.0.1:50051".parse().expect("address"),
            db: "sqlite://layup.db".into(),
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(2),
            body_limit_bytes: 64 << 20,
            max_mold_triangles: 2_000_000,
            lease_s: 30.0,
            heartbeat_s: 1.0,
            poll_s: 0.5,
            max_attempts: 3,
            max_lease_expiries: 20,
            backoff_base_s: 2.0,
            backoff_max_s: 300.0,
            tokens: Vec::new(),
            tls: None,
            monitor_max_points: 5_000_000,
            planner_nice: 10,
            mold_dir: None,
            max_planning_s: None,
            retain_finished_s: None,
            log: "info".into(),
        }
    }
}

/// A configuration problem, naming the setting and where it came from.
#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {setting}: {reason}")]
pub struct ConfigError {
    pub source_name: String,
    pub setting: String,
    pub reason: String,
}

fn err(source: &str, setting: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        source_name: source.into(),
        setting: setting.into(),
        reason: reason.into(),
    }
}

/// Command-line overrides (the `layup serve` flags).
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub config: Option<PathBuf>,
    pub http: Option<SocketAddr>,
    pub grpc: Option<SocketAddr>,
    pub db: Option<String>,
    pub workers: Option<usize>,
    pub mold_dir: Option<PathBuf>,
}

impl Config {
    /// Defaults ← TOML file (`--config` or `LAYUP_CONFIG`) ← environment ← flags.
    pub fn load(
        flags: &Overrides,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Config, ConfigError> {
        let file = flags
            .config
            .clone()
            .or_else(|| env("LAYUP_CONFIG").map(PathBuf::from));
        let mut c = match file {
            Some(path) => {
                let name = path.display().to_string();
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| err(&name, "(file)", e.to_string()))?;
                Self::from_toml(&text).map_err(|(setting, reason)| err(&name, &setting, reason))?
            }
            None => Config::default(),
        };
        c.apply_env(env)?;
        if let Some(v) = flags.http {
            c.http = v;
        }
        if let Some(v) = flags.grpc {
            c.grpc = v;
        }
        if let Some(v) = &flags.db {
            c.db = v.clone();
        }
        if let Some(v) = flags.workers {
            c.workers = v;
        }
        if let Some(v) = &flags.mold_dir {
            c.mold_dir = Some(v.clone());
        }
        c.validate().map_err(|(s, r)| err("configuration", &s, r))?;
        Ok(c)
    }

    /// Parses a TOML configuration; the error names the setting.
    pub fn from_toml(text: &str) -> Result<Config, (String, String)> {
        let de = toml::Deserializer::parse(text).map_err(|e| ("(syntax)".into(), e.to_string()))?;
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            (path, e.into_inner().message().to_string())
        })
    }

    fn apply_env(&mut self, env: &dyn Fn(&str) -> Option<String>) -> Result<(), ConfigError> {
        fn parse<T: std::str::FromStr>(name: &str, v: &str) -> Result<T, ConfigError>
        where
            T::Err: std::fmt::Display,
        {
            v.trim()
                .parse()
                .map_err(|e: T::Err| err("environment", name, format!("`{v}`: {e}")))
        }
        macro_rules! take {
            ($name:literal, $field:expr) => {
                if let Some(v) = env($name) {
                    $field = parse($name, &v)?;
                }
            };
        }
        take!("LAYUP_HTTP", self.http);
        take!("LAYUP_GRPC", self.grpc);
        take!("LAYUP_WORKERS", self.workers);
        take!("LAYUP_BODY_LIMIT_BYTES", self.body_limit_bytes);
        take!("LAYUP_MAX_MOLD_TRIANGLES", self.max_mold_triangles);
        take!("LAYUP_LEASE_S", self.lease_s);
        take!("LAYUP_HEARTBEAT_S", self.heartbeat_s);
        take!("LAYUP_POLL_S", self.poll_s);
        take!("LAYUP_MAX_ATTEMPTS", self.max_attempts);
        take!("LAYUP_MAX_LEASE_EXPIRIES", self.max_lease_expiries);
        take!("LAYUP_BACKOFF_BASE_S", self.backoff_base_s);
        take!("LAYUP_BACKOFF_MAX_S", self.backoff_max_s);
        take!("LAYUP_MONITOR_MAX_POINTS", self.monitor_max_points);
        take!("LAYUP_PLANNER_NICE", self.planner_nice);
        if let Some(v) = env("LAYUP_MAX_PLANNING_S") {
            self.max_planning_s = Some(parse("LAYUP_MAX_PLANNING_S", &v)?);
        }
        if let Some(v) = env("LAYUP_RETAIN_FINISHED_S") {
            self.retain_finished_s = Some(parse("LAYUP_RETAIN_FINISHED_S", &v)?);
        }
        if let Some(v) = env("LAYUP_DB") {
            self.db = v;
        }
        if let Some(v) = env("LAYUP_LOG") {
            self.log = v;
        }
        if let Some(v) = env("LAYUP_MOLD_DIR") {
            self.mold_dir = Some(PathBuf::from(v));
        }
        if let Some(v) = env("LAYUP_TOKENS") {
            self.tokens = parse_tokens(&v).map_err(|r| err("environment", "LAYUP_TOKENS", r))?;
        }
        match (env("LAYUP_TLS_CERT"), env("LAYUP_TLS_KEY")) {
            (Some(cert), Some(key)) => {
                self.tls = Some(TlsConfig {
                    cert: cert.into(),
                    key: key.into(),
                })
            }
            (None, None) => {}
            _ => {
                return Err(err(
                    "environment",
                    "LAYUP_TLS_CERT",
                    "LAYUP_TLS_CERT and LAYUP_TLS_KEY go together",
                ));
            }
        }
        Ok(())
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    name.to_string(),
                    format!("must be a positive number, got {v}"),
                ))
            }
        };
        positive("lease_s", self.lease_s)?;
        positive("heartbeat_s", self.heartbeat_s)?;
        positive("poll_s", self.poll_s)?;
        positive("backoff_base_s", self.backoff_base_s)?;
        positive("backoff_max_s", self.backoff_max_s)?;
        if self.heartbeat_s >= self.lease_s {
            return Err((
                "heartbeat_s".into(),
                format!(
                    "must be shorter than lease_s ({} s), got {} s",
                    self.lease_s, self.heartbeat_s
                ),
            ));
        }
        if !self.db.starts_with("sqlite:") {
            return Err((
                "db".into(),
                format!(
                    "must be a SQLite URL (`sqlite://PATH`, e.g. sqlite://layup.db): the queue lives in one SQLite file; got `{}`",
                    self.db
                ),
            ));
        }
        if self.workers == 0 || self.workers > 256 {
            return Err((
                "workers".into(),
                format!("must be 1..=256, got {}", self.workers),
            ));
        }
        if self.max_attempts == 0 {
            return Err(("max_attempts".into(), "must be at least 1".into()));
        }
        if self.max_lease_expiries == 0 {
            return Err(("max_lease_expiries".into(), "must be at least 1".into()));
        }
        if self.body_limit_bytes < 1024 {
            return Err(("body_limit_bytes".into(), "must be at least 1024".into()));
        }
        if self.monitor_max_points == 0 {
            return Err(("monitor_max_points".into(), "must be positive".into()));
        }
        if !(0..=19).contains(&self.planner_nice) {
            return Err((
                "planner_nice".into(),
                format!("must be 0..=19, got {}", self.planner_nice),
            ));
        }
        if let Some(t) = self.max_planning_s {
            if !(t.is_finite() && (1.0..=1e6).contains(&t)) {
                return Err((
                    "max_planning_s".into(),
                    format!("must be in [1, 1e6] s, got {t}"),
                ));
            }
        }
        if let Some(t) = self.retain_finished_s {
            if !(t.is_finite() && (60.0..=1e10).contains(&t)) {
                return Err((
                    "retain_finished_s".into(),
                    format!("must be in [60, 1e10] s, got {t}"),
                ));
            }
        }
        if self.max_mold_triangles == 0 {
            return Err(("max_mold_triangles".into(), "must be positive".into()));
        }
        for (i, t) in self.tokens.iter().enumerate() {
            if t.token.len() < 16 {
                return Err((
                    format!("tokens[{i}].token"),
                    "must be at least 16 characters".into(),
                ));
            }
            if t.roles.is_empty() {
                return Err((
                    format!("tokens[{i}].roles"),
                    "give at least one role".into(),
                ));
            }
        }
        Ok(())
    }
}

/// `LAYUP_TOKENS`: `token=role+role,token=role` (roles: submit, cell, read).
pub fn parse_tokens(v: &str) -> Result<Vec<TokenConfig>, String> {
    v.split(',')
        .filter(|s| !s.trim().is_empty())
        .enumerate()
        .map(|(i, item)| {
            let (token, roles) = item.trim().split_once('=').ok_or_else(|| {
                format!(
                    "entry {i}: expected `token=role+role`, got `{}`",
                    item.trim()
                )
            })?;
            let roles = roles
                .split('+')
                .map(|r| {
                    Role::parse(r.trim()).ok_or_else(|| {
                        format!("entry {i}: unknown role `{r}` (submit, cell, read)")
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            Ok(TokenConfig {
                token: token.trim().to_string(),
                roles,
                name: None,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env_of(pairs: &'static [(&'static str, &'static str)]) -> impl Fn(&str) -> Option<String> {
        move |k| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn file_then_environment_then_flags() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("layup.toml");
        std::fs::write(
            &path,
            r#"
http = "0.0.0.0:9000"
grpc = "0.0.0.0:9001"
workers = 3
lease_s = 20.0
[[tokens]]
token = "mes-token-0123456789"
roles = ["submit", "read"]
[tls]
cert = "/etc/layup/cert.pem"
key = "/etc/layup/key.pem"
"#,
        )
        .unwrap();
        let flags = Overrides {
            config: Some(path.clone()),
            workers: Some(5),
            ..Overrides::default()
        };
        let c = Config::load(
            &flags,
            &env_of(&[("LAYUP_GRPC", "127.0.0.1:7000"), ("LAYUP_LEASE_S", "12")]),
        )
        .unwrap();
        assert_eq!(c.http, "0.0.0.0:9000".parse().unwrap());
        assert_eq!(c.grpc, "127.0.0.1:7000".parse().unwrap());
        assert_eq!(c.workers, 5);
        assert_eq!(c.lease_s, 12.0);
        assert_eq!(c.tokens[0].roles, [Role::Submit, Role::Read]);
        assert_eq!(
            c.tls.as_ref().unwrap().key,
            PathBuf::from("/etc/layup/key.pem")
        );
        // Defaults stay where nothing was said.
        assert_eq!(c.max_attempts, 3);
        assert_eq!(c.max_lease_expiries, 20);
    }

    #[test]
    fn bad_settings_are_named() {
        let e = Config::from_toml("workers = \"many\"").unwrap_err();
        assert_eq!(e.0, "workers");
        let e = Config::from_toml("wrokers = 2").unwrap_err();
        assert!(e.1.contains("wrokers"), "{e:?}");
        let e =
            Config::load(&Overrides::default(), &env_of(&[("LAYUP_WORKERS", "0")])).unwrap_err();
        assert_eq!(e.setting, "workers");
        let e =
            Config::load(&Overrides::default(), &env_of(&[("LAYUP_LEASE_S", "abc")])).unwrap_err();
        assert_eq!(e.setting, "LAYUP_LEASE_S");
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_TOKENS", "short=read")]),
        )
        .unwrap_err();
        assert_eq!(e.setting, "tokens[0].token");
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_TOKENS", "long-enough-token-123=admin")]),
        )
        .unwrap_err();
        assert!(e.reason.contains("admin"), "{e}");
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_TLS_CERT", "/c.pem")]),
        )
        .unwrap_err();
        assert!(e.reason.contains("LAYUP_TLS_KEY"));
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_PLANNER_NICE", "20")]),
        )
        .unwrap_err();
        assert_eq!(e.setting, "planner_nice");
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_MAX_PLANNING_S", "0.5")]),
        )
        .unwrap_err();
        assert_eq!(e.setting, "max_planning_s");
        let c = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_MAX_PLANNING_S", "3600")]),
        )
        .unwrap();
        assert_eq!(c.max_planning_s, Some(3600.0));
        assert_eq!(Config::default().max_planning_s, None);
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_RETAIN_FINISHED_S", "10")]),
        )
        .unwrap_err();
        assert_eq!(e.setting, "retain_finished_s");
        let c = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_RETAIN_FINISHED_S", "604800")]),
        )
        .unwrap();
        assert_eq!(c.retain_finished_s, Some(604800.0));
        assert_eq!(Config::default().retain_finished_s, None);
        let c = Config::from_toml("retain_finished_s = 2592000").unwrap();
        assert_eq!(c.retain_finished_s, Some(2592000.0));
        // The queue is one SQLite file: another database's URL is named, not tried as a file.
        let e = Config::load(
            &Overrides::default(),
            &env_of(&[("LAYUP_DB", "postgres://db.example/layup")]),
        )
        .unwrap_err();
        assert_eq!(e.setting, "db");
        assert!(e.reason.contains("sqlite://"), "{e}");
    }

    #[test]
    fn the_example_config_in_deploy_is_valid() {
        let c = Config::from_toml(include_str!("../../deploy/layup.example.toml")).unwrap();
        c.validate().unwrap();
        assert_eq!(c.tokens.len(), 2);
        assert_eq!(c.workers, 2);
    }

    #[test]
    fn token_list_from_the_environment() {
        let t = parse_tokens("aaaaaaaaaaaaaaaa=submit+read, bbbbbbbbbbbbbbbb=cell").unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t[0].roles, [Role::Submit, Role::Read]);
        assert_eq!(t[1].token, "bbbbbbbbbbbbbbbb");
        assert!(parse_tokens("nocolon").is_err());
    }
}
