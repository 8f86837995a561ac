//! Live CAN: a SocketCAN socket as a record source ([`socket`]), replaying a log onto a bus
//! on a monotonic clock ([`replay`]), and the monitor's loop around the shared pipeline
//! ([`monitor`]).

pub mod monitor;
pub mod replay;
pub mod socket;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag set by SIGINT or SIGTERM (signal-hook). The first signal asks for a clean stop;
/// a second one ends the process at once (exit code 130), for when the stop hangs.
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag));
        let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
    }
    flag
}
