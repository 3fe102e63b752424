//! The missions and the scenario file that names one.
//!
//! - [`scenario`]: the file's schema, reading with errors that name the line, validation,
//!   the deterministic set-up, and `--set`'s edits.
//! - [`scope`]: which other UAVs a UAV hears, derived from the scenario.
//! - [`fusion_node`]: one sensor's filter and exchange, as a pure state machine.
//! - [`summary`]: `summary.json`, the figures of one run.

pub mod fusion_node;
pub mod scenario;
pub mod scope;
pub mod summary;

pub use summary::{Death, Summary};
