//! Where a computing role runs its networks: the `learner.device` and `reward.device` config
//! keys. `cpu` (the default) is burn's `flex` backend, which every build has; `cuda[:N]` and
//! `wgpu[:N]` need a build with `--features cuda` / `--features wgpu`; `wgpu-cpu` is wgpu's
//! software adapter (Mesa's lavapipe under Vulkan), used to test the GPU code path on a
//! machine without a GPU. The actors always run on the CPU.

use std::collections::HashMap;
use std::fmt;
use std::str::FromStr;
use std::sync::Mutex;

use burn::prelude::Device;

/// A parsed device setting (`cpu`, `cuda[:N]`, `wgpu[:N]`, `wgpu-cpu`); prints back in the
/// same form (index 0 without its `:0`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum DeviceSpec {
    /// burn's `flex` CPU backend (the default; the CPU fast paths apply).
    #[default]
    Cpu,
    /// CUDA device N (`cuda` = `cuda:0`); needs `--features cuda`.
    Cuda(usize),
    /// wgpu on discrete GPU N (`wgpu` = `wgpu:0`); needs `--features wgpu`.
    Wgpu(usize),
    /// wgpu on the software (CPU) adapter, e.g. Mesa's lavapipe; needs `--features wgpu`.
    WgpuCpu,
}

/// Whether this build has the AVX-512 kernels (the `avx512` feature, on by default): gemm's
/// and the fused passes', chosen at run time on CPUs with AVX-512.
pub const AVX512_KERNELS: bool = cfg!(feature = "avx512");

/// The widest CPU kernel family this build runs on this CPU: "avx512", "avx2" or "generic"
/// (logged by the learner; `.ci/run`'s AVX2 pass checks it).
pub fn cpu_kernels() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX512_KERNELS && std::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return "avx2";
        }
    }
    "generic"
}

/// What the parser accepts, for error messages.
pub const DEVICE_SYNTAX: &str = "expected cpu, cuda[:N], wgpu[:N] or wgpu-cpu";

impl FromStr for DeviceSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<DeviceSpec, String> {
        let index = |rest: &str| -> Result<usize, String> {
            match rest {
                "" => Ok(0),
                r => r
                    .strip_prefix(':')
                    .and_then(|n| n.parse::<usize>().ok())
                    .filter(|&n| n < 256)
                    .ok_or_else(|| format!("{s:?} is not a device ({DEVICE_SYNTAX})")),
            }
        };
        match s {
            "cpu" => Ok(DeviceSpec::Cpu),
            "wgpu-cpu" => Ok(DeviceSpec::WgpuCpu),
            _ if s.starts_with("cuda") => index(&s[4..]).map(DeviceSpec::Cuda),
            _ if s.starts_with("wgpu") => index(&s[4..]).map(DeviceSpec::Wgpu),
            _ => Err(format!("{s:?} is not a device ({DEVICE_SYNTAX})")),
        }
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSpec::Cpu => write!(f, "cpu"),
            DeviceSpec::Cuda(0) => write!(f, "cuda"),
            DeviceSpec::Cuda(n) => write!(f, "cuda:{n}"),
            DeviceSpec::Wgpu(0) => write!(f, "wgpu"),
            DeviceSpec::Wgpu(n) => write!(f, "wgpu:{n}"),
            DeviceSpec::WgpuCpu => write!(f, "wgpu-cpu"),
        }
    }
}

/// Devices opened by this process, so a second [`DeviceSpec::open`] of the same one (the
/// learner's networks and its scorer, two tests in one binary) reuses the runtime instead of
/// failing to initialise it twice.
static OPENED: Mutex<Option<HashMap<DeviceSpec, Device>>> = Mutex::new(None);

impl DeviceSpec {
    /// The cargo feature this device needs, `None` for the CPU.
    pub fn feature(&self) -> Option<&'static str> {
        match self {
            DeviceSpec::Cpu => None,
            DeviceSpec::Cuda(_) => Some("cuda"),
            DeviceSpec::Wgpu(_) | DeviceSpec::WgpuCpu => Some("wgpu"),
        }
    }

    /// Is this build able to open the device at all (its feature compiled in)?
    pub fn compiled(&self) -> bool {
        match self.feature() {
            None => true,
            Some("cuda") => cfg!(feature = "cuda"),
            Some(_) => cfg!(feature = "wgpu"),
        }
    }

    /// Open the device (plain, not autodiff) for config key `key` (e.g. `learner.device`).
    /// Fails with one line when the build lacks the device's feature
    /// (`learner.device = "wgpu" needs a build with --features wgpu`) or when the device is
    /// absent (no such CUDA device, no wgpu adapter of that kind).
    pub fn open(&self, key: &str) -> Result<Device, String> {
        if let Some(feature) = self.feature().filter(|_| !self.compiled()) {
            return Err(format!(
                "{key} = \"{self}\" needs a build with --features {feature}"
            ));
        }
        let mut opened = OPENED.lock().unwrap_or_else(|e| e.into_inner());
        let opened = opened.get_or_insert_with(HashMap::new);
        if let Some(d) = opened.get(self) {
            return Ok(d.clone());
        }
        let device = self
            .open_new()
            .map_err(|why| format!("{key} = \"{self}\": {why}"))?;
        opened.insert(*self, device.clone());
        Ok(device)
    }

    fn open_new(&self) -> Result<Device, String> {
        match *self {
            DeviceSpec::Cpu => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            DeviceSpec::Wgpu(n) => open_wgpu(burn::tensor::DeviceKind::DiscreteGpu(n)),
            #[cfg(feature = "wgpu")]
            DeviceSpec::WgpuCpu => open_wgpu(burn::tensor::DeviceKind::Cpu),
            #[cfg(feature = "cuda")]
            DeviceSpec::Cuda(n) => open_cuda(n),
            #[allow(unreachable_patterns)]
            _ => unreachable!("checked by compiled()"),
        }
    }
}

#[cfg(feature = "wgpu")]
fn open_wgpu(kind: burn::tensor::DeviceKind) -> Result<Device, String> {
    Device::wgpu_options()
        .device_kind(kind)
        .init()
        .map_err(|e| short_wgpu_error(&e.to_string()))
}

/// wgpu's "no adapter" error as one short line: the adapters it found by name only, not
/// their whole debug dump.
#[cfg_attr(not(feature = "wgpu"), allow(dead_code))]
fn short_wgpu_error(e: &str) -> String {
    let e = e.lines().next().unwrap_or("");
    let Some(at) = e.find(", adapters [") else {
        return e.to_string();
    };
    let names: Vec<&str> = e[at..]
        .split("name: \"")
        .skip(1)
        .filter_map(|n| n.split('"').next())
        .collect();
    format!(
        "{} (adapters: {})",
        &e[..at],
        if names.is_empty() {
            "none".into()
        } else {
            names.join(", ")
        }
    )
}

#[cfg(feature = "cuda")]
fn open_cuda(n: usize) -> Result<Device, String> {
    use burn::tensor::DeviceType;
    // Listing opens the driver; a machine without one panics inside cudarc.
    let found = std::panic::catch_unwind(|| Device::enumerate(DeviceType::Cuda).len())
        .map_err(|_| "no CUDA driver (libcuda.so) could be loaded".to_string())?;
    if n >= found {
        return Err(format!("no CUDA device {n} (found {found})"));
    }
    Ok(Device::cuda(n))
}

/// Is `device` (plain or autodiff) the `flex` CPU device? The CPU fast paths (packed MA
/// inputs, the concurrent critic/actor steps) are chosen only there.
pub fn is_flex(device: &Device) -> bool {
    // Device equality ignores autodiff; flex has a single device.
    *device == Device::flex()
}

/// The variable naming the device the parity tests compare flex with (default `wgpu-cpu`).
pub const PARITY_DEVICE_VAR: &str = "IMAGINE_PARITY_DEVICE";

/// The device the parity tests compare flex with: wgpu's software adapter (`wgpu-cpu`, Mesa's
/// lavapipe) unless [`PARITY_DEVICE_VAR`] names another (`wgpu` on a machine with a GPU: the
/// device check, deploy/device_check.sh), opened with Mesa kept quiet ([`quiet_mesa`]).
/// Panics with the parse or open error.
pub fn parity_device_for_tests(key: &str) -> (DeviceSpec, Device) {
    quiet_mesa();
    let name = std::env::var(PARITY_DEVICE_VAR).unwrap_or_else(|_| "wgpu-cpu".into());
    let spec: DeviceSpec = name
        .parse()
        .unwrap_or_else(|e| panic!("{PARITY_DEVICE_VAR}: {e}"));
    let device = spec.open(key).unwrap_or_else(|e| match spec {
        DeviceSpec::WgpuCpu => panic!("{e} (install mesa-vulkan-drivers and libvulkan1)"),
        _ => panic!("{e}"),
    });
    (spec, device)
}

/// Give this process a private 0700 `XDG_RUNTIME_DIR`, once, before the first device opens
/// (Mesa complains on every start without a valid one). For tests: call it before any thread
/// that reads the environment exists.
pub fn quiet_mesa() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("imagine-xdg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))
            .expect("its mode set");
        // SAFETY: called before any device (and so any thread reading the environment) exists.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    });
}

/// The device a benchmark's `--device D` names (default `cpu`), opened; panics with the
/// one-line reason on a bad value or a device that cannot be opened.
pub fn bench_device(args: &[String]) -> (DeviceSpec, Device) {
    let spec: DeviceSpec = args
        .windows(2)
        .find(|w| w[0] == "--device")
        .map_or("cpu", |w| w[1].as_str())
        .parse()
        .unwrap_or_else(|e| panic!("--device: {e}"));
    let device = spec.open("--device").unwrap_or_else(|e| panic!("{e}"));
    (spec, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_form_and_prints_it_back() {
        for (s, d) in [
            ("cpu", DeviceSpec::Cpu),
            ("cuda", DeviceSpec::Cuda(0)),
            ("cuda:1", DeviceSpec::Cuda(1)),
            ("wgpu", DeviceSpec::Wgpu(0)),
            ("wgpu:2", DeviceSpec::Wgpu(2)),
            ("wgpu-cpu", DeviceSpec::WgpuCpu),
        ] {
            assert_eq!(s.parse::<DeviceSpec>(), Ok(d), "{s}");
            assert_eq!(d.to_string().parse::<DeviceSpec>(), Ok(d));
        }
        for bad in [
            "", "gpu", "cuda:", "cuda:x", "wgpu:-1", "wgpu0", "cpu:0", "CUDA",
        ] {
            let e = bad.parse::<DeviceSpec>().unwrap_err();
            assert!(e.contains("is not a device (expected cpu"), "{bad:?}: {e}");
        }
    }

    #[test]
    fn a_wgpu_adapter_list_is_shortened_to_names() {
        let e = "No adapter available for WgpuDevice { kind: DiscreteGpu(0), backend: Auto }: \
                 No Discrete GPU device found, adapters [AdapterInfo { name: \"llvmpipe (LLVM \
                 15.0.6, 256 bits)\", vendor: 65541, device_type: Cpu }]";
        assert_eq!(
            short_wgpu_error(e),
            "No adapter available for WgpuDevice { kind: DiscreteGpu(0), backend: Auto }: No \
             Discrete GPU device found (adapters: llvmpipe (LLVM 15.0.6, 256 bits))"
        );
        assert_eq!(short_wgpu_error("other\nmore"), "other");
    }

    #[test]
    fn cpu_is_flex_and_a_missing_feature_is_one_line() {
        let d = DeviceSpec::Cpu.open("learner.device").unwrap();
        assert!(is_flex(&d) && is_flex(&d.clone().autodiff()));
        if !cfg!(feature = "wgpu") {
            assert_eq!(
                DeviceSpec::Wgpu(0).open("learner.device").unwrap_err(),
                "learner.device = \"wgpu\" needs a build with --features wgpu"
            );
        }
        if !cfg!(feature = "cuda") {
            assert_eq!(
                DeviceSpec::Cuda(1).open("reward.device").unwrap_err(),
                "reward.device = \"cuda:1\" needs a build with --features cuda"
            );
        }
    }
}
