//! Errors in what the user gave us (files, flags, values): they exit with code 2.

use std::fmt;

/// A problem with user input, phrased as one line naming the file, field and value.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// Returns early with an [`InputError`] built like `format!`.
#[macro_export]
macro_rules! input_bail {
    ($($arg:tt)*) => {
        return Err(anyhow::Error::new($crate::input_error::InputError(format!($($arg)*))))
    };
}

/// Wraps any error as an input error with a prefix naming where it came from.
pub fn input<E: fmt::Display>(context: impl fmt::Display) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow::Error::new(InputError(format!("{context}: {e}")))
}

/// Whether `e` is the user's (exit code 2): an [`InputError`] or an invalid problem
/// anywhere in its chain.
pub fn is_input(e: &anyhow::Error) -> bool {
    e.chain()
        .any(|c| c.is::<InputError>() || c.is::<medirl_core::problem::ProblemError>())
}
