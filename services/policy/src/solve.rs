//! A task's POMDP solve, off the decision path.
//!
//! A new task's solve (tens to a hundred milliseconds of CPU for a floor plan, more for a
//! building's rooms) used to run on tokio's blocking pool at the priority of everything else.
//! On a base station that is already busy deciding for running tasks (the 20-robot soak: 5
//! tasks, a new one every few seconds, 2 cores) it took a core from them for as long as it ran,
//! and their rounds waited. It now runs on a thread of its own at the lowest CPU priority
//! (nice 19 on Linux): a waiting decision preempts it, and it uses what the decisions leave.
//! The new task's first command waits for its solve in any case.

/// The nice value of a solve thread (Linux; elsewhere the thread keeps the process's).
pub const SOLVE_NICE: i32 = 19;

/// Why a solve thread gave no result.
#[derive(Debug, thiserror::Error)]
pub enum SolveThreadError {
    #[error("could not start the solve thread: {0}")]
    Spawn(#[source] std::io::Error),
    #[error("the solve thread panicked: {0}")]
    Panicked(String),
}

/// Runs `f` on a new low-priority thread and waits for it without holding a runtime thread.
pub async fn in_background<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, SolveThreadError> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::Builder::new()
        .name("policy-solve".into())
        .spawn(move || {
            lower_priority();
            let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
        })
        .map_err(SolveThreadError::Spawn)?;
    match rx.await {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(panic)) => Err(SolveThreadError::Panicked(panic_text(&*panic))),
        Err(_) => Err(SolveThreadError::Panicked(
            "it ended without a result".into(),
        )),
    }
}

fn panic_text(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Sets the calling thread's nice value to [`SOLVE_NICE`]. On Linux a thread has its own nice
/// value, set by `setpriority` on its thread id. A failure leaves the thread as it was.
#[cfg(target_os = "linux")]
fn lower_priority() {
    // SAFETY: `gettid` takes no arguments and cannot fail.
    let tid = unsafe { libc::syscall(libc::SYS_gettid) };
    // SAFETY: `setpriority` reads only its integer arguments.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS as _, tid as libc::id_t, SOLVE_NICE) };
    if rc != 0 {
        tracing::debug!(
            error = %std::io::Error::last_os_error(),
            "could not lower the solve thread's priority"
        );
    }
}

#[cfg(not(target_os = "linux"))]
fn lower_priority() {}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_solve_returns_its_value_and_a_panic_is_an_error() {
        assert_eq!(in_background(|| 6 * 7).await.unwrap(), 42);
        let err = in_background(|| -> u32 { panic!("no policy") })
            .await
            .unwrap_err();
        assert!(err.to_string().contains("no policy"), "{err}");
    }

    #[cfg(target_os = "linux")]
    #[tokio::test]
    async fn the_solve_thread_runs_at_the_lowest_priority() {
        // The thread's own nice value, read back inside it.
        let nice = in_background(|| {
            // SAFETY: as in `lower_priority`.
            let tid = unsafe { libc::syscall(libc::SYS_gettid) };
            // SAFETY: `getpriority` reads only its integer arguments.
            unsafe { libc::getpriority(libc::PRIO_PROCESS as _, tid as libc::id_t) }
        })
        .await
        .unwrap();
        assert_eq!(nice, SOLVE_NICE);
    }
}
