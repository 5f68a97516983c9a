//! Where and on how many threads the networks run. libtorch and rayon each get `threads`
//! (oversubscribed cores made libtorch 10x slower here), and the device is named on the
//! command line: `cpu`, `cuda`, `cuda:N`, or `auto` (the first GPU if there is one).

use tch::Device;

pub fn set_threads(threads: usize) {
    let threads = threads.max(1);
    tch::set_num_threads(threads as i32);
    // Only the first call configures rayon's global pool; later calls keep it.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
}

pub fn parse_device(name: &str) -> Result<Device, String> {
    let device = match name {
        "cpu" => Device::Cpu,
        "auto" => Device::cuda_if_available(),
        "cuda" => Device::Cuda(0),
        other => match other.strip_prefix("cuda:").and_then(|n| n.parse::<usize>().ok()) {
            Some(n) => Device::Cuda(n),
            None => return Err(format!("unknown device {other:?}: expected cpu, cuda, cuda:N or auto")),
        },
    };
    if let Device::Cuda(n) = device {
        let available = tch::Cuda::device_count() as usize;
        if n >= available {
            return Err(format!(
                "device {name}: this machine has {available} CUDA devices visible to libtorch"
            ));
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
