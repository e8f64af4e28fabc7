//! The one error type of the library. Every message names the problem and, where there is one, the fix.

use thiserror::Error;

/// Errors returned by grove. The library never panics on user input; it returns one of these.
#[derive(Debug, Error)]
pub enum Error {
    /// An environment name that is not in the registry.
    #[error("unknown environment `{name}`; valid names: {valid}")]
    UnknownEnv {
        /// The name asked for.
        name: String,
        /// The registry's names, comma-separated.
        valid: String,
    },

    /// A slice passed to a batched call has the wrong length.
    #[error("{what}: expected {expected} values ({shape}), got {got}")]
    Shape {
        /// The array (e.g. `root state`).
        what: &'static str,
        /// Its shape in symbols and numbers (e.g. `[S] = [4]`).
        shape: String,
        /// The length that shape asks for.
        expected: usize,
        /// The length passed.
        got: usize,
    },

    /// An action index outside `0..A`.
    #[error(
        "invalid action {action} for tree/env {index}: `{env}` has {num_actions} actions (0..{num_actions})"
    )]
    InvalidAction {
        /// The environment's name.
        env: String,
        /// The tree (or environment) the action was for.
        index: usize,
        /// The action passed.
        action: u32,
        /// A, the environment's number of actions.
        num_actions: usize,
    },

    /// A configuration value that cannot work (names the key and what is allowed).
    #[error("invalid configuration: {0}")]
    Config(String),

    /// A network or evaluator produced a non-finite number.
    #[error("non-finite evaluator output: {0}")]
    NonFinite(String),

    /// The network library (candle) failed.
    #[error("network error: {0}")]
    Network(String),

    /// The GPU device was lost, ran out of memory, or failed a readback. The search state on the
    /// device is gone; a new planner (or the CPU backend) starts over from the roots.
    #[error(
        "GPU device error: {0}; create the planner again, or use the CPU backend (`--backend cpu`)"
    )]
    Device(String),

    /// The call was stopped from outside ([`crate::interrupt::request`], e.g. Ctrl-C in the
    /// Python bindings); the message says what stopped and what was kept.
    #[error("interrupted: {0}")]
    Interrupted(String),

    /// Reading or writing a file failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done, with the path (e.g. `reading runs/x/config.toml`).
        context: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    /// Shorthand for a configuration error.
    pub fn config(msg: impl Into<String>) -> Self {
        Error::Config(msg.into())
    }

    /// Shorthand for a device error.
    pub fn device(msg: impl Into<String>) -> Self {
        Error::Device(msg.into())
    }

    /// Wraps an I/O error with the path or action that failed.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        let mut context = context.into();
        // ENOSPC: say so, and what to do (the previous good file is kept; see write_atomic).
        if source.kind() == std::io::ErrorKind::StorageFull || source.raw_os_error() == Some(28) {
            context.push_str(
                " (the disk is full: free space or write to another folder, then resume)",
            );
        }
        Error::Io { context, source }
    }
}

impl From<candle_core::Error> for Error {
    fn from(e: candle_core::Error) -> Self {
        Error::Network(e.to_string())
    }
}

/// Checks that a name a user gave (an environment, preset, variant, backend ...) has no
/// surrounding whitespace and is not empty: names are matched exactly, and they end up in folder
/// names. `what` names the kind in the error.
pub fn check_name(what: &str, name: &str) -> Result<()> {
    if name.is_empty() {
        return Err(Error::config(format!("empty {what} name")));
    }
    if name.trim() != name {
        return Err(Error::config(format!(
            "{what} name `{name}` has surrounding whitespace; write `{}`",
            name.trim()
        )));
    }
    Ok(())
}

/// `Result` with grove's [`Error`](enum@Error).
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks that `got == expected`, else returns a [`Error::Shape`] naming the array and its shape.
pub fn check_len(
    what: &'static str,
    shape: impl FnOnce() -> String,
    expected: usize,
    got: usize,
) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::Shape {
            what,
            shape: shape(),
            expected,
            got,
        })
    }
}
