//! Every message decswarm sends, the key expressions they travel on, and the only
//! encode/decode pair.
//!
//! Call sites never name the codec: [`encode`] and [`decode`] are the whole interface, so
//! it stays swappable from this one file. The frame is `[WIRE_VERSION: u8][bincode 2
//! standard config body]`; decode rejects a wrong version and trailing bytes. Wire types
//! are plain numbers and arrays, never nalgebra types (see `docs/wire.md`).

mod codec;
pub mod event;
pub mod keys;
mod msg;

pub use codec::{decode, encode, DecodeError, MAX_MESSAGE_BYTES, WIRE_VERSION};
pub use event::{Event, FaultSource, Level};
pub use keys::Keys;
pub use msg::*;
