//! Device memory as a limit: what the device can give ([`DeviceMemory`]), what a piece of work
//! will allocate ([`MemoryNeed`]), and the check between the two ([`crate::gpu::Gpu::check_memory`])
//! that runs before anything is allocated, so a run too large for the device stops with an
//! error that names the need, the limit and what to do, instead of failing half-way.
//!
//! What the device can give comes from three places:
//! - the largest single allocation: wgpu's `max_buffer_size` (on Vulkan it is the driver's
//!   `maxMemoryAllocationSize` or less: wgpu caps it at 2 GiB - 1 on Linux for drivers other
//!   than NVIDIA's; lavapipe refuses any texture over 2 GiB);
//! - the device-local memory the driver reports (Vulkan's largest `DEVICE_LOCAL` heap) for a
//!   GPU;
//! - for a CPU adapter (lavapipe), whose "device memory" is the process's own heap and whose
//!   reported heap is not enforced, the host's available memory now (`MemAvailable` in
//!   `/proc/meminfo`, where there is one).
//!
//! Other backends report no memory size: there only the single-allocation limit and a cap the
//! application sets apply, and wgpu's allocation errors (caught by [`crate::gpu::Gpu::scoped`]) are
//! the last line.

/// What the device can give, as far as wgpu and the driver tell.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceMemory {
    /// Largest single buffer or texture, bytes (wgpu's `max_buffer_size`).
    pub max_allocation: u64,
    /// Largest device-local heap the driver reports (Vulkan), bytes.
    pub device_heap: Option<u64>,
    /// Allocations come out of host memory (a CPU adapter): the host's available memory bounds
    /// them, and the reported heap does not.
    pub host_memory: bool,
}

impl DeviceMemory {
    /// The total a new piece of work may allocate now, in bytes, and what that limit is (for
    /// the message); `None` when nothing is known.
    pub fn available(&self) -> Option<(u64, String)> {
        if self.host_memory {
            if let Some(b) = host_available_bytes() {
                return Some((b, "the host memory available now (a CPU adapter allocates host memory)".into()));
            }
        }
        self.device_heap.map(|b| (b, "this device's memory".to_string()))
    }
}

/// What a piece of work will allocate on the device.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MemoryNeed {
    /// What it is ("a 3840x2160 pair (network at 3840x2176)").
    pub what: String,
    /// Its parts, for the message: (name, bytes).
    pub parts: Vec<(String, u64)>,
    /// The largest single allocation among them: (what, bytes).
    pub largest: (String, u64),
    /// Bytes the work frees before it allocates (a graph it replaces): available again then.
    pub freed: u64,
}

impl MemoryNeed {
    pub fn new(what: impl Into<String>) -> MemoryNeed {
        MemoryNeed { what: what.into(), ..Default::default() }
    }

    /// Adds a part of `bytes` whose largest single allocation is `largest` (named `largest_what`).
    pub fn add(&mut self, part: impl Into<String>, bytes: u64, largest_what: impl Into<String>, largest: u64) {
        self.parts.push((part.into(), bytes));
        if largest > self.largest.1 {
            self.largest = (largest_what.into(), largest);
        }
    }

    /// Total bytes.
    pub fn bytes(&self) -> u64 {
        self.parts.iter().map(|p| p.1).sum()
    }

    /// "activations 1.2 GiB, weights 9.7 MiB, ..." (the parts that are not empty).
    pub fn parts_text(&self) -> String {
        let v: Vec<String> = self.parts.iter().filter(|p| p.1 > 0).map(|(n, b)| format!("{n} {}", crate::error::mib(*b))).collect();
        v.join(", ")
    }
}

fn meminfo_field(text: &str, key: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    let kb: u64 = line[key.len()..].trim().trim_end_matches("kB").trim().parse().ok()?;
    kb.checked_mul(1024)
}

/// The host's available memory now (`MemAvailable`), where the system says (Linux).
pub fn host_available_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    meminfo_field(&text, "MemAvailable:")
}

/// This process's resident memory (`/proc/self/statm`), where the system says (Linux).
pub fn host_rss_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    // statm counts pages: 4 KiB on x86-64 (some aarch64 kernels use 16 or 64 KiB pages, where
    // this is a lower bound)
    Some(pages * 4096)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meminfo_parses() {
        let t = "MemTotal:       24576000 kB\nMemFree:         1000 kB\nMemAvailable:   16000000 kB\n";
        assert_eq!(meminfo_field(t, "MemAvailable:"), Some(16_000_000 * 1024));
        assert_eq!(meminfo_field(t, "Nope:"), None);
    }

    #[test]
    fn need_sums_and_keeps_the_largest() {
        let mut n = MemoryNeed::new("x");
        n.add("a", 100, "a0", 60);
        n.add("b", 50, "b0", 50);
        n.add("c", 0, "c0", 0);
        assert_eq!(n.bytes(), 150);
        assert_eq!(n.largest, ("a0".to_string(), 60));
        assert_eq!(n.parts_text(), "a 0.0 MiB, b 0.0 MiB");
    }
}
