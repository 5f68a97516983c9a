//! How much memory this process may plan on: the machine's available memory, or less where a
//! cgroup (a container, a Slurm job) caps it, since MemAvailable reports the host's.

const GIB: f64 = (1u64 << 30) as f64;

/// Bytes as GiB, for messages.
pub fn gib(bytes: f64) -> f64 {
    bytes / GIB
}

/// What a run may use when it names no limit: 70% of the available memory (the models' memory
/// fit, measured at smaller sizes, ran ~15% low at 20 GiB: keep a margin).
pub fn default_limit_gib() -> f64 {
    available_memory().map_or(f64::INFINITY, |b| 0.7 * gib(b as f64))
}

/// MemAvailable of the machine, or the room left under this process's cgroup v2 limit where
/// that is smaller; `None` where neither can be read (not Linux).
pub fn available_memory() -> Option<u64> {
    let machine = meminfo_available();
    let cgroup = cgroup_room();
    match (machine, cgroup) {
        (Some(m), Some(c)) => Some(m.min(c)),
        (m, c) => m.or(c),
    }
}

fn meminfo_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("MemAvailable:"))?
        .split_whitespace()
        .nth(1)?
        .parse::<u64>()
        .ok()
        .map(|k| k * 1024)
}

/// memory.max - memory.current of this process's cgroup (v2), if it has a limit.
fn cgroup_room() -> Option<u64> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let path = own.lines().find_map(|l| l.strip_prefix("0::"))?;
    let dir = std::path::Path::new("/sys/fs/cgroup").join(path.trim_start_matches('/'));
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).ok();
    let max: u64 = read("memory.max")?.trim().parse().ok()?; // "max" (no limit) does not parse
    let current: u64 = read("memory.current")?.trim().parse().ok()?;
    Some(max.saturating_sub(current))
}

/// The exit status of a process the watchdog stopped (sysexits' EX_TEMPFAIL: try again smaller).
pub const OVER_MEMORY: i32 = 75;

/// Stops this process, with a message naming `what` it was doing, once its resident memory
/// passes a ceiling. The doors that allocate check a fitted estimate first; a fit that runs
/// low (the ghost-particle GNS's ran ~1.5x low on some frames) must still not take the machine
/// from the user, and the kernel's OOM killer would take a process without a word.
pub struct Watchdog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How often the watchdog looks: page faults add a few GiB per second at most on these
/// machines, well inside the ceiling's margin.
const WATCH_EVERY: std::time::Duration = std::time::Duration::from_millis(20);

impl Watchdog {
    /// Watches against `ceiling` bytes of resident memory; `None` where this platform reports
    /// none (not Linux).
    pub fn start(ceiling: u64, what: impl Into<String>) -> Option<Watchdog> {
        resident_bytes()?;
        let what = what.into();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("memory-watchdog".into())
            .spawn(move || {
                while !flag.load(std::sync::atomic::Ordering::Relaxed) {
                    if let Some(rss) = resident_bytes().filter(|&r| r > ceiling) {
                        eprintln!(
                            "error: {what}: resident memory reached {:.1} GiB, past the ceiling of {:.1} GiB \
                             (the resident size at start plus {:.0}% of the memory then available): stopped \
                             before it takes the machine; the memory estimate at the start ran low, \
                             so please report it with the command",
                            gib(rss as f64),
                            gib(ceiling as f64),
                            100.0 * CEILING_SHARE,
                        );
                        // SAFETY: _exit ends the process without running other threads' code
                        // (the embedded interpreter's exit handlers could allocate more).
                        unsafe { libc::_exit(OVER_MEMORY) };
                    }
                    std::thread::sleep(WATCH_EVERY);
                }
            })
            .ok()?;
        Some(Watchdog {
            stop,
            thread: Some(thread),
        })
    }

    /// The default ceiling: this process's resident size now plus `CEILING_SHARE` of the
    /// memory available now (a cgroup's limit included).
    pub fn default_ceiling() -> Option<u64> {
        Some(resident_bytes()? + (CEILING_SHARE * available_memory()? as f64) as u64)
    }
}

/// What the watchdog lets a process take of the memory available at its start: more than the
/// doors' planned 70% (their estimates' margin), less than all of it.
pub const CEILING_SHARE: f64 = 0.85;

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// This process's resident memory, bytes (Linux's /proc/self/statm, in pages).
pub fn resident_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf only reads a system constant.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * u64::try_from(page).ok()?)
}

/// CPU seconds this process has used (all its threads): the solver's and the models' cost read
/// the same on a loaded or an idle machine.
pub fn process_cpu_seconds() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Set in the child that `the_watchdog_stops_a_process_past_its_ceiling` starts.
    const WATCHDOG_CHILD: &str = "HGBENCH_WATCHDOG_CHILD";

    #[test]
    fn the_watchdog_stops_a_process_past_its_ceiling() {
        if std::env::var_os(WATCHDOG_CHILD).is_some() {
            let ceiling = resident_bytes().unwrap() + (256 << 20);
            let _watchdog = Watchdog::start(ceiling, "the test's child").unwrap();
            // Touched pages (a non-zero fill), 16 MiB every 5 ms, up to 2 GiB.
            let mut held = Vec::new();
            for _ in 0..128 {
                held.push(vec![1u8; 16 << 20]);
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            std::process::exit(0);
        }
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            // Uncaptured: the harness would keep the message and lose it at _exit.
            .args([
                "--exact",
                "resources::tests::the_watchdog_stops_a_process_past_its_ceiling",
                "--nocapture",
            ])
            .env(WATCHDOG_CHILD, "1")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(OVER_MEMORY), "{stderr}");
        assert!(stderr.contains("the test's child: resident memory reached"), "{stderr}");
    }

    #[test]
    fn the_resident_size_is_what_the_kernel_reports_in_status() {
        let status_kib: u64 = std::fs::read_to_string("/proc/self/status")
            .unwrap()
            .lines()
            .find(|l| l.starts_with("VmRSS:"))
            .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
            .unwrap();
        let statm = resident_bytes().expect("Linux has /proc/self/statm");
        // Read a moment apart: within 16 MiB of each other.
        assert!(
            statm.abs_diff(status_kib * 1024) < 16 << 20,
            "{statm} vs {status_kib} KiB"
        );
    }

    #[test]
    fn a_linux_machine_reports_some_available_memory_below_its_total() {
        let total: u64 = std::fs::read_to_string("/proc/meminfo")
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .split_whitespace()
            .nth(1)
            .unwrap()
            .parse::<u64>()
            .unwrap()
            * 1024;
        let available = available_memory().expect("Linux has /proc/meminfo");
        assert!(available > 0 && available <= total, "{available} of {total}");
        assert!(default_limit_gib() < gib(total as f64));
    }
}
