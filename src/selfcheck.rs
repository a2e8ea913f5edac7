//! A start-up self-check: tiny runs of every kernel the engine uses, against answers the CPU
//! references compute, so that a driver that computes wrong results is caught before it
//! gives wrong depth.
//!
//! Each check runs the real op (the same shader, variant and pipeline constants the network
//! uses, from the device's pipeline cache) on seeded data at sizes that leave partial
//! workgroups in x and y, on an output first filled with NaN: an element the kernel fails to
//! write shows. On lavapipe the checks cost well under a second once the driver has compiled
//! the shaders (Mesa keeps compiled shaders on disk); the pipelines they build are the ones
//! the network needs anyway, so the first run only moves the compile earlier.
//!
//! ```no_run
//! let gpu = drnet_wgpu::Gpu::from_env()?;
//! let report = gpu.self_check()?; // Err(Error::SelfCheck { .. }) names the adapter and driver
//! println!("{report}");
//! # Ok::<(), drnet_wgpu::Error>(())
//! ```
//!
//! Tests build the checks with [`checks`], change an expected value and run them with
//! [`verify`] to see the mismatch caught.

use std::time::Duration;

use web_time::Instant;

use crate::error::{Error, Result};
use crate::gpu::adapter::describe;
use crate::gpu::device::Gpu;
use crate::gpu::kernel::{run, Op};
pub use crate::ops::Check;
use crate::ops::OPS;

/// What the self-check's error adds for `backend`: on a machine with no Vulkan driver
/// installed wgpu falls back to its OpenGL backend, and the fix is the driver.
fn backend_hint(backend: wgpu::Backend) -> String {
    if backend == wgpu::Backend::Gl {
        ". This is wgpu's OpenGL backend, which the engine is not built for: install a Vulkan driver (on a \
         machine without a GPU, Mesa's CPU one; Debian/Ubuntu: `apt-get install mesa-vulkan-drivers`, as \
         scripts/setup.sh does)"
            .to_string()
    } else {
        String::new()
    }
}

/// What [`verify`] found: every check's name and largest error, and the time taken.
#[derive(Clone, Debug)]
pub struct Report {
    pub adapter: String,
    pub checks: Vec<(&'static str, f32)>,
    pub elapsed: Duration,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let worst = self.checks.iter().map(|c| c.1).fold(0.0f32, f32::max);
        write!(
            f,
            "{} kernel runs match the CPU's answers (largest error {worst:.1e}) in {:.2} s",
            self.checks.len(),
            self.elapsed.as_secs_f64()
        )
    }
}

impl Gpu {
    /// Runs every kernel the engine uses once on tiny inputs and compares with the CPU's
    /// answers; an [`Error::SelfCheck`] names the adapter, its driver and what differed.
    pub fn self_check(&self) -> Result<Report> {
        pollster::block_on(self.self_check_async())
    }

    /// [`Gpu::self_check`] without blocking, as a browser needs.
    pub async fn self_check_async(&self) -> Result<Report> {
        let t0 = Instant::now();
        let mut report = verify_async(self, &checks(self)?).await?;
        report.elapsed = t0.elapsed();
        Ok(report)
    }
}

/// Builds the checks on `gpu`: every op's runs (its [`crate::ops::OpDecl::checks`]), in the op
/// table's order: one run of each pipeline the network uses and of the optional
/// post-processing filters.
pub fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let mut v = Vec::new();
    for op in OPS {
        v.extend((op.checks)(gpu)?);
    }
    Ok(v)
}

/// Runs `checks` (all in one submission) and compares every output with its expected
/// values. Fails with [`Error::SelfCheck`] listing the checks that differ.
pub fn verify(gpu: &Gpu, checks: &[Check]) -> Result<Report> {
    pollster::block_on(verify_async(gpu, checks))
}

/// [`verify`] without blocking.
pub async fn verify_async(gpu: &Gpu, checks: &[Check]) -> Result<Report> {
    let t0 = Instant::now();
    let ops: Vec<&Op> = checks.iter().map(|c| &c.op).collect();
    run(gpu, &ops)?;
    let mut failed = Vec::new();
    let mut passed = Vec::new();
    for c in checks {
        let got = c.read(gpu).await?;
        match c.mismatch(&got) {
            Some((i, g, w, n)) => failed.push(format!(
                "{}: {n} of {} values wrong, e.g. element {i} is {g} instead of {w}",
                c.name,
                got.len()
            )),
            None => {
                let err = got.iter().zip(&c.want).map(|(g, w)| (g - w).abs() / w.abs().max(1.0)).fold(0.0f32, f32::max);
                passed.push((c.name, err));
            }
        }
    }
    if !failed.is_empty() {
        let driver = if gpu.info.driver.is_empty() && gpu.info.driver_info.is_empty() {
            "unknown".to_string()
        } else {
            format!("{} {}", gpu.info.driver, gpu.info.driver_info).trim().to_string()
        };
        return Err(Error::SelfCheck {
            adapter: describe(&gpu.info),
            driver,
            failed: failed.join("; "),
            of: checks.len(),
            hint: backend_hint(gpu.info.backend),
        });
    }
    Ok(Report { adapter: describe(&gpu.info), checks: passed, elapsed: t0.elapsed() })
}

#[cfg(test)]
mod tests {
    /// A machine without a Vulkan driver gets GL; the error says which driver to install.
    #[test]
    fn gl_backend_hint_names_the_driver() {
        assert!(super::backend_hint(wgpu::Backend::Gl).contains("mesa-vulkan-drivers"));
        assert_eq!(super::backend_hint(wgpu::Backend::Vulkan), "");
    }
}
