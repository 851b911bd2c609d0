//! The simulated rig's subcommands: `sim`, `study`, and `identify` (on a real bus or on the
//! simulated rig).

pub mod identify;
pub mod sim;
pub mod study;

use controller::cli::Failure;

/// Lay `--truth KEY=VALUE` settings over the emulated rig's truth of `config`.
///
/// # Errors
/// A setting without `=`, or a key or value the truth does not take (exit code 2).
pub fn apply_truth(config: &mut rig::Config, settings: &[String]) -> Result<(), Failure> {
    for setting in settings {
        let (key, value) = setting.split_once('=').ok_or_else(|| {
            Failure::usage(anyhow::anyhow!("--truth {setting:?}: expected KEY=VALUE"))
        })?;
        config
            .truth
            .set(key.trim(), value.trim())
            .map_err(|e| Failure::usage(anyhow::anyhow!("--truth {setting}: {e}")))?;
    }
    Ok(())
}
