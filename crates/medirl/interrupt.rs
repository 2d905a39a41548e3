//! Ctrl-C (SIGINT) during training: the first asks the loop to stop after its current
//! step, which it does by writing a checkpoint and exiting with code 130; a second one,
//! or any once the loop is over, exits at once with the same code.

use anyhow::{Context, Result};
use signal_hook::consts::SIGINT;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The exit code of a command ended by SIGINT (128 + 2), as shells report it.
pub const EXIT_CODE: u8 = 130;

/// A training loop stopped between two steps; its message says where and how to resume.
#[derive(Debug)]
pub struct Interrupted(pub String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// Whether Ctrl-C was pressed since [`Interrupt::arm`].
pub struct Interrupt {
    requested: Arc<AtomicBool>,
}

impl Interrupt {
    /// Installs the handlers. They stay for the rest of the process: signal-hook cannot
    /// give SIGINT its default action back, so [`Interrupt::disarm`] makes it exit instead.
    pub fn arm() -> Result<Self> {
        let requested = Arc::new(AtomicBool::new(false));
        // Registered first, so it sees the flag as an earlier Ctrl-C left it: set, it exits.
        signal_hook::flag::register_conditional_shutdown(
            SIGINT,
            i32::from(EXIT_CODE),
            Arc::clone(&requested),
        )
        .context("installing the Ctrl-C handler")?;
        signal_hook::flag::register(SIGINT, Arc::clone(&requested))
            .context("installing the Ctrl-C handler")?;
        Ok(Self { requested })
    }

    pub fn requested(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }

    /// From now on Ctrl-C exits at once: past the loop there is no step to finish.
    pub fn disarm(&self) {
        self.requested.store(true, Ordering::SeqCst);
    }
}
