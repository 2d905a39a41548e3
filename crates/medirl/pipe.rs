//! Closed pipes. Rust ignores `SIGPIPE`, so a write to a closed stdout (`medirl log inspect
//! LOG | head -1`) returns `EPIPE` and `println!` panics (exit 101). A Unix tool instead
//! ends quietly, killed by the signal (the shell reports 141). Restoring the default
//! disposition does that for every command at once.

/// Gives `SIGPIPE` its default disposition (terminate); a no-op off Unix.
pub fn end_quietly_on_closed_pipes() {
    #[cfg(unix)]
    // SAFETY: signal() with SIG_DFL installs no handler; it is called first in main, before
    // any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
