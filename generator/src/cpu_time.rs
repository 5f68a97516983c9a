//! The solver's cost is reported in CPU seconds (its threads and Taichi's), so that a frame's
//! cost reads the same on a loaded or an idle machine.

/// CPU seconds this process has used (all its threads).
pub fn process_cpu_seconds() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}
