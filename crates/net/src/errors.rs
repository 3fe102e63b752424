//! Counting the messages a process drops, and reporting the counts to the orchestrator.

use std::time::{Duration, Instant};

use decswarm_core::ids::AgentId;
use decswarm_proto::{encode, DecodeError, ErrorReport, Keys};
use zenoh::Session;

use crate::zenoh;

/// The least time between two reports of a process's counts.
const REPORT_EVERY: Duration = Duration::from_millis(100);

/// A process's dropped-message counts, sent on `metrics/<role>/<i>/errors` whenever they
/// changed (at most every 100 ms) and once more at exit.
pub struct Errors {
    pub counts: ErrorReport,
    key: String,
    sent: ErrorReport,
    last: Instant,
}

impl Errors {
    pub fn new(keys: &Keys, who: AgentId) -> Self {
        Errors {
            counts: ErrorReport::default(),
            key: keys.errors(who),
            sent: ErrorReport::default(),
            last: Instant::now(),
        }
    }
    pub fn decode(&mut self, e: &DecodeError) {
        self.counts.count(e);
    }
    pub fn stale(&mut self) {
        self.counts.add_stale();
    }
    /// A message that decoded but is not what its key says, or holds numbers out of range.
    pub fn malformed(&mut self) {
        self.counts.add_malformed();
    }
    /// Counts `n` waits that ran out on a neighbour whose new subscription had not delivered.
    pub fn late(&mut self, n: u64) {
        self.counts.late = self.counts.late.saturating_add(n);
    }
    /// Adds counts gathered elsewhere (a callback's own tally).
    pub fn add(&mut self, d: &ErrorReport) {
        self.counts.malformed = self.counts.malformed.saturating_add(d.malformed);
        self.counts.version = self.counts.version.saturating_add(d.version);
        self.counts.stale = self.counts.stale.saturating_add(d.stale);
        self.counts.late = self.counts.late.saturating_add(d.late);
    }
    /// Sends the counts if they changed and the last report is 100 ms old (or `force`).
    pub async fn report(&mut self, session: &Session, force: bool) {
        if let Some((key, bytes)) = self.due(force) {
            if let Err(e) = session.put(&key, bytes).await {
                tracing::warn!("put {key}: {e}");
            }
        }
    }
    /// When the next report is due: None while the counts are those last sent. A task
    /// that sends the reports can sleep until then instead of waking every 100 ms.
    pub fn due_at(&self) -> Option<Instant> {
        (self.counts != self.sent).then(|| self.last + REPORT_EVERY)
    }
    /// The report to send now, if one is due (see `report`), marked as sent: for a caller
    /// that holds the counts under a lock and sends after releasing it.
    pub fn due(&mut self, force: bool) -> Option<(String, Vec<u8>)> {
        if self.counts == self.sent || (!force && self.last.elapsed() < REPORT_EVERY) {
            return None;
        }
        self.sent = self.counts.clone();
        self.last = Instant::now();
        Some((self.key.clone(), encode(&self.counts)))
    }
}
