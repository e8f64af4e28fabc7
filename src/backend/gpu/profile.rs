//! Profiling a GPU search (`Executor::set_profiling`): a profiled search submits each kernel on
//! its own and waits for it ([`timed`]), so it runs slower than an unprofiled one (one submission
//! per search), and charges the time to the kernel's phase ([`charge`]).

use super::super::PhaseTimes;
use super::device::GpuContext;
use super::pipelines::Kernel;
use crate::error::{Error, Result};

/// Seconds from before `submit` (one kernel's submission) until the device has finished it.
pub(super) fn timed(ctx: &GpuContext, submit: impl FnOnce()) -> Result<f64> {
    let t0 = std::time::Instant::now();
    submit();
    ctx.device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::device(format!("lost while waiting: {e}")))?;
    Ok(t0.elapsed().as_secs_f64())
}

/// Adds `dt` seconds of kernel `k` to its phase of `times`: select, expand, backup, the
/// evaluation (the roots' preparation and every evaluator kernel), or other.
pub(super) fn charge(times: &mut PhaseTimes, k: Kernel, dt: f64) {
    match k {
        Kernel::Select => times.select += dt,
        Kernel::Expand => times.expand += dt,
        Kernel::Backup => times.backup += dt,
        Kernel::RootPrepare
        | Kernel::EvaluateUniform
        | Kernel::EvaluateMlp
        | Kernel::EvaluateMlpRows
        | Kernel::MlpInput
        | Kernel::MlpHiddenTiled
        | Kernel::MlpHiddenRows
        | Kernel::MlpHiddenLanes
        | Kernel::MlpHeads => times.evaluate += dt,
        _ => times.other += dt,
    }
}
