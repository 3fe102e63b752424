//! The one codec: a version byte, then bincode 2 (standard config: little-endian,
//! variable-length integers) of the serde value.

use serde::{de::DeserializeOwned, Serialize};
use thiserror::Error;

/// Format version carried as the first byte of every message.
pub const WIRE_VERSION: u8 = 12;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum DecodeError {
    #[error("empty message")]
    Empty,
    #[error("wire version {0}, expected {WIRE_VERSION}")]
    Version(u8),
    #[error("malformed body: {0}")]
    Body(String),
    #[error("{0} trailing bytes after the message")]
    Trailing(usize),
}

/// Largest message accepted: a length prefix in a hostile message cannot make decode
/// allocate more than this.
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Encodes a message with its version byte.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = vec![WIRE_VERSION];
    // Serialising plain structs of numbers, strings and vectors into a Vec cannot fail.
    bincode::serde::encode_into_std_write(msg, &mut out, config()).expect("encoding into a Vec cannot fail");
    out
}

/// Decodes a message, rejecting a wrong version, a malformed body and trailing bytes.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let (&v, body) = bytes.split_first().ok_or(DecodeError::Empty)?;
    if v != WIRE_VERSION {
        return Err(DecodeError::Version(v));
    }
    let (msg, used) =
        bincode::serde::decode_from_slice(body, config()).map_err(|e| DecodeError::Body(e.to_string()))?;
    if used != body.len() {
        return Err(DecodeError::Trailing(body.len() - used));
    }
    Ok(msg)
}
