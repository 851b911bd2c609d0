//! The controller's subcommands on a real bus and offline: one module each (`design`,
//! `identify`, `run`, `probe`, `timing`, `decode`), and what every subcommand of the
//! `controller` program shares.
//!
//! Exit codes: 0 success, 1 runtime failure (safe-stopped), 2 bad usage or configuration.

pub mod decode;
pub mod design;
pub mod identify;
pub mod probe;
pub mod realtime;
pub mod run;
pub mod timing;

/// Log to stderr, filtered by `RUST_LOG` (default: info).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Load the rig configuration from `path`, or the embedded default.
///
/// # Errors
/// An unreadable file or an invalid configuration (exit code 2), naming the bad value.
pub fn load_config(path: Option<&std::path::Path>) -> Result<rig::Config, Failure> {
    rig::Config::load(path).map_err(Failure::usage)
}

/// An error that ends the program with a given exit code and a one-line reason.
#[derive(Debug)]
pub struct Failure {
    pub code: u8,
    pub error: anyhow::Error,
}

impl Failure {
    /// Bad usage or configuration (exit code 2).
    pub fn usage(error: impl Into<anyhow::Error>) -> Self {
        Failure {
            code: 2,
            error: error.into(),
        }
    }

    /// Runtime failure (exit code 1).
    pub fn runtime(error: impl Into<anyhow::Error>) -> Self {
        Failure {
            code: 1,
            error: error.into(),
        }
    }
}
