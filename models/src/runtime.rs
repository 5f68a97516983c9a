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
            return Err(format!("device {name}: this machine has {available} CUDA devices visible to libtorch"));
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
