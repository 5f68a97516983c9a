//! Where and on how many threads the networks run. libtorch and rayon each get `threads`
//! (oversubscribed cores made libtorch 10x slower here), and the device is named on the
//! command line: `cpu`, `cuda`, `cuda:N`, or `auto` (the first GPU if there is one).

use commands::Compute;
use tch::Device;

/// The machine's cores, the default for threads and worker processes.
/// Waits for queued GPU work, so wall-clock timings mean something there.
pub fn sync(device: Device) {
    if let Device::Cuda(n) = device {
        tch::Cuda::synchronize(n as i64);
    }
}

/// Whether `device` computes bfloat16 natively. A CPU without AVX512-BF16 (AMX hosts have it)
/// or Arm's BF16 leaves libtorch emulating it: on an AVX2-only AMD EPYC (Zen 3) host a bf16
/// 512^3 matmul ran at 1.3 GFLOP/s against f32's 56-78 (`scripts/bf16_probe.py`, two runs),
/// and HGN's pair MLP ([24000 x 259] -> 128 -> 128) 25x slower than in f32. CUDA is taken to
/// have it (bf16 since Ampere).
pub fn native_bf16(device: Device) -> bool {
    match device {
        Device::Cpu => cpu_has_bf16(),
        _ => true,
    }
}

#[cfg(target_arch = "x86_64")]
fn cpu_has_bf16() -> bool {
    std::arch::is_x86_feature_detected!("avx512bf16")
}

#[cfg(target_arch = "aarch64")]
fn cpu_has_bf16() -> bool {
    std::arch::is_aarch64_feature_detected!("bf16")
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn cpu_has_bf16() -> bool {
    false
}

/// Sets the thread counts `compute` asks for and resolves its device.
pub fn setup(compute: &Compute) -> Result<Device, DeviceError> {
    set_threads(compute.threads());
    parse_device(&compute.device)
}

pub fn set_threads(threads: usize) {
    let threads = threads.max(1);
    tch::set_num_threads(threads as i32);
    // Only the first call configures rayon's global pool; later calls keep it.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    #[error("unknown device {0:?}: expected cpu, cuda, cuda:N or auto")]
    Unknown(String),
    #[error("device {name}: this machine has {available} CUDA devices visible to libtorch")]
    Missing { name: String, available: usize },
}

pub fn parse_device(name: &str) -> Result<Device, DeviceError> {
    let device = match name {
        "cpu" => Device::Cpu,
        "auto" => Device::cuda_if_available(),
        "cuda" => Device::Cuda(0),
        other => match other.strip_prefix("cuda:").and_then(|n| n.parse::<usize>().ok()) {
            Some(n) => Device::Cuda(n),
            None => return Err(DeviceError::Unknown(other.into())),
        },
    };
    if let Device::Cuda(n) = device {
        let available = tch::Cuda::device_count() as usize;
        if n >= available {
            return Err(DeviceError::Missing {
                name: name.into(),
                available,
            });
        }
    }
    Ok(device)
}

pub fn device_name(device: Device) -> String {
    match device {
        Device::Cpu => "cpu".into(),
        Device::Cuda(n) => format!("cuda:{n}"),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// glibc returns every large freed block to the kernel (mmap above 128 KiB-32 MiB, trimming
/// above 128 KiB), and a graph network frees and re-allocates the same GiBs every step: GNS
/// spent ~45% of its time re-faulting pages here. These settings keep freed heap cached, so
/// peak RSS counts what the process really holds. They must be in the environment at exec
/// (`mallopt` takes an int and cannot set a trim threshold above 2 GiB): the binary re-executes
/// itself with them (`with_allocator_tunables`), and its child processes inherit them.
pub const ALLOCATOR_TUNABLES: (&str, &str) = (
    "GLIBC_TUNABLES",
    "glibc.malloc.mmap_threshold=4294967296:glibc.malloc.trim_threshold=68719476736",
);

/// Re-executes the running binary with `ALLOCATOR_TUNABLES` in its environment unless a
/// `GLIBC_TUNABLES` is there already (the user's own settings win). Returns only if nothing
/// was to be done or the exec failed (then the process goes on with glibc's defaults).
pub fn with_allocator_tunables() {
    use std::os::unix::process::CommandExt;
    let (key, value) = ALLOCATOR_TUNABLES;
    if std::env::var_os(key).is_some() {
        return;
    }
    let Ok(exe) = std::env::current_exe() else {
        return;
    };
    let error = std::process::Command::new(exe)
        .args(std::env::args_os().skip(1))
        .env(key, value)
        .exec();
    tracing::warn!("cannot re-execute with {key} set ({error}): glibc's default allocator settings apply");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bf16 check agrees with the kernel's view of this CPU (`avx512_bf16` among its flags in
    /// /proc/cpuinfo on x86-64 Linux), and a GPU is taken to have it.
    #[test]
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    fn native_bf16_is_the_cpus_avx512_bf16_flag() {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").expect("/proc/cpuinfo");
        let flags = cpuinfo.lines().find(|l| l.starts_with("flags")).expect("a flags line");
        let listed = flags.split_whitespace().any(|f| f == "avx512_bf16");
        assert_eq!(native_bf16(Device::Cpu), listed, "{flags}");
        assert!(native_bf16(Device::Cuda(0)));
    }
}
