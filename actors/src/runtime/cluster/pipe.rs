//! A forwarding thread: every message on a set of topics of one endpoint is
//! sent on the same topic of another — the only thing a gateway does with
//! the run's messages. A `gate` may refuse a message (it is then dropped and
//! counted, see [`super::admit`]) or observe it (the learner's gateway keeps
//! the newest weights for hosts that join later).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::runtime::transport::{Endpoint, Subscriber, Topic, TransportError};

/// Counters of one pipe, read by the gateway's status line.
#[derive(Debug, Default)]
pub struct PipeCounters {
    /// Messages forwarded.
    pub forwarded: AtomicU64,
    /// Payload bytes forwarded.
    pub bytes: AtomicU64,
    /// Of those, bytes of rollout fragments.
    pub fragment_bytes: AtomicU64,
    /// Messages refused by the gate (dropped).
    pub dropped: AtomicU64,
    /// Nanoseconds since the Unix epoch of the last message that arrived (forwarded or not), 0 = none.
    pub last_seen_ns: AtomicU64,
}

/// What a gate says about one message: forward it (`Ok(true)`), hold it
/// back silently (`Ok(false)`, e.g. the learner's `Stop` of a rollback, which
/// must not end the hosts), or refuse it (`Err(why)`: dropped and counted).
pub type Gate<'a> = dyn FnMut(Topic, &[u8]) -> Result<bool, String> + 'a;

/// Forwards `topics` from `from` to `to` until `stop` is set (then drains what
/// is queued once more and returns). `from`'s waiter must be rung by these
/// topics. Refused messages are counted in `counters.dropped`; the first few
/// reasons are printed, prefixed with `what`. `first` messages are sent on
/// `to` before anything else and repeated every second until a message on
/// their topic is forwarded (a subscriber that connected late still gets
/// them; only for idempotent messages such as the newest weights).
#[allow(clippy::too_many_arguments)]
pub fn run(
    what: &str,
    from: &dyn Endpoint,
    to: &dyn Endpoint,
    topics: &[Topic],
    gate: &mut Gate<'_>,
    stop: &AtomicBool,
    counters: &Arc<PipeCounters>,
    first: &[(Topic, Vec<u8>)],
    on_ready: &mut dyn FnMut(),
) -> Result<(), TransportError> {
    let mut subs: Vec<(Topic, Box<dyn Subscriber>)> =
        topics.iter().map(|&t| from.subscriber(t, 64).map(|s| (t, s))).collect::<Result<_, _>>()?;
    let mut pubs = topics.iter().map(|&t| to.publisher(t, 64 * 1024)).collect::<Result<Vec<_>, _>>()?;
    let mut waiter = from.waiter()?;
    on_ready();
    let mut reported = 0u32;
    let mut last_report = Instant::now();
    let mut repeat: Vec<(Topic, Vec<u8>)> = first.to_vec();
    let mut last_repeat = Instant::now() - Duration::from_secs(10);
    loop {
        let stopping = stop.load(Ordering::SeqCst);
        if !repeat.is_empty() && last_repeat.elapsed() >= Duration::from_secs(1) {
            for (topic, msg) in &repeat {
                if let Some(i) = topics.iter().position(|t| t == topic) {
                    pubs[i].send_bytes(msg)?;
                }
            }
            last_repeat = Instant::now();
        }
        let mut any = false;
        for ((topic, sub), publ) in subs.iter_mut().zip(pubs.iter_mut()) {
            while let Some(msg) = sub.recv_bytes()? {
                any = true;
                counters.last_seen_ns.store(crate::runtime::wire::now_ns(), Ordering::SeqCst);
                match gate(*topic, &msg) {
                    Ok(false) => {}
                    Ok(true) => {
                        publ.send_bytes(&msg)?;
                        repeat.retain(|(t, _)| t != topic);
                        counters.forwarded.fetch_add(1, Ordering::Relaxed);
                        counters.bytes.fetch_add(msg.len() as u64, Ordering::Relaxed);
                        if *topic == Topic::Fragments {
                            counters.fragment_bytes.fetch_add(msg.len() as u64, Ordering::Relaxed);
                        }
                    }
                    Err(why) => {
                        let n = counters.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                        // A flood of bad messages must not flood the terminal.
                        if reported < 5 || last_report.elapsed() > Duration::from_secs(10) {
                            eprintln!("{what}: dropped a message on {} ({why}); {n} dropped so far", topic.name());
                            reported += 1;
                            last_report = Instant::now();
                        }
                    }
                }
            }
        }
        if stopping {
            return Ok(());
        }
        if !any {
            waiter.wait(Duration::from_millis(50))?;
        }
    }
}
