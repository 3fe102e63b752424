//! One file per subcommand.

pub mod solve;

use std::fmt;

/// A command's failure: a one-sentence message and the exit status it maps to.
#[derive(Debug)]
pub struct CmdError {
    pub message: String,
    /// 2 for bad input (usage, files, schema), 1 for a failure while running.
    pub code: u8,
}

impl CmdError {
    pub fn input(message: impl Into<String>) -> Self {
        CmdError { message: message.into(), code: 2 }
    }
    pub fn exit_code(&self) -> u8 {
        self.code
    }
}

impl fmt::Display for CmdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl From<std::io::Error> for CmdError {
    fn from(e: std::io::Error) -> Self {
        CmdError { message: e.to_string(), code: 1 }
    }
}
