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

#[cfg(test)]
mod tests {
    use super::*;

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
