//! What a restarted policy picks up from its state directory (`--state-dir`): the record of
//! the tasks a policy before it saw end, and the journals of those it was running.

use crate::core::{Output, PolicyCore};
use crate::journal;
use crate::PolicySettings;
use sarp_bus::core::Now;
use sarp_bus::service::ServiceContext;

/// Hands `core` what the state directory holds (nothing without one): the ended tasks first,
/// so that a repeated assignment of one is answered with its end, then each running task's
/// journal to resume. The outputs of the resumed tasks.
pub(crate) fn restore(
    ctx: &ServiceContext,
    settings: &PolicySettings,
    core: &mut PolicyCore,
    now: Now,
) -> Vec<Output> {
    let Some(dir) = &settings.state_dir else {
        return Vec::new();
    };
    match journal::ended(dir, crate::core::ENDED_TASKS_KEPT) {
        Ok(ended) => core.remember_ended(ended),
        Err(e) => {
            tracing::error!("cannot read the record of ended tasks: {e}");
            ctx.counters.add_extra("journal_errors", 1.0);
        }
    }
    let mut out = Vec::new();
    for (path, resumed) in resumable(ctx, dir) {
        out.extend(core.resume(now, path, resumed));
    }
    out
}

/// The journals in the state directory, read back (a torn tail cut); one that cannot be read
/// is reported, counted and renamed `*.bad`, so that it is not tried at every start.
fn resumable(
    ctx: &ServiceContext,
    dir: &std::path::Path,
) -> Vec<(std::path::PathBuf, journal::Resumed)> {
    let paths = match journal::list(dir) {
        Ok(p) => p,
        Err(e) => {
            tracing::error!("cannot list the task journals: {e}");
            ctx.counters.add_extra("journal_errors", 1.0);
            return Vec::new();
        }
    };
    let mut out = Vec::new();
    for path in paths {
        match journal::read(&path) {
            Ok(r) => {
                if r.cut_bytes > 0 {
                    tracing::warn!(path = %path.display(), cut_bytes = r.cut_bytes, "torn last line of a task journal cut");
                    ctx.counters.add_extra("journal_tail_cut", 1.0);
                }
                out.push((path, r));
            }
            Err(e) => {
                tracing::error!("{e}; set aside as .bad");
                ctx.counters.add_extra("journal_errors", 1.0);
                let _ = std::fs::rename(&path, path.with_extension("jsonl.bad"));
            }
        }
    }
    out
}
