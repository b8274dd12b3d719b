//! The `latentact` command line.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    quiet_loader_warning();
    let cli = latentact::cli::Cli::parse();
    match latentact::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The Vulkan loader prints a harmless warning when XDG_RUNTIME_DIR is unset;
/// give it a private one. Cosmetic only, so it lives here in the binary (the
/// library never touches the environment; tests and `.ci/run` export the
/// variable themselves, or see the warning).
fn quiet_loader_warning() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        // One fixed directory, not one per run: nothing is written into it.
        let dir = std::env::temp_dir().join("latentact-xdg");
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            // SAFETY: first thing in main, before any thread starts.
            unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
        }
    }
}
