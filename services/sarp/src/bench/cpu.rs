//! CPU time of processes, for the benches' CPU per decision next to their wall times: what a
//! decision costs the machine, which a latency alone does not say (a decision that waits on
//! the network is slow and cheap; one that computes is slow and dear).
//!
//! Linux's `/proc/<pid>/stat` (user and system time of the process and its threads), read
//! at the start and the end of a measured stretch.

use std::time::Duration;

/// User plus system CPU time of process `pid` so far; `None` if it cannot be read (the
/// process is gone, or this is not Linux).
pub fn process_cpu(pid: u32) -> Option<Duration> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat(&stat, ticks_per_second())
}

fn ticks_per_second() -> f64 {
    // SAFETY: sysconf only reads a configuration value.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// utime + stime (fields 14 and 15) of a `/proc/<pid>/stat` line. The command name (field 2)
/// is in parentheses and may hold spaces and parentheses itself: the fields are counted from
/// its last `)`.
fn parse_stat(stat: &str, ticks: f64) -> Option<Duration> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let mut fields = rest.split_ascii_whitespace().skip(11);
    let utime: u64 = fields.next()?.parse().ok()?;
    let stime: u64 = fields.next()?.parse().ok()?;
    Some(Duration::from_secs_f64((utime + stime) as f64 / ticks))
}

/// CPU time of named processes over a stretch: started with their CPU so far, finished with
/// what each spent since.
#[derive(Debug, Clone)]
pub struct CpuMeter {
    start: Vec<(String, u32, Duration)>,
}

impl CpuMeter {
    pub fn start(processes: &[(String, u32)]) -> Self {
        Self {
            start: processes
                .iter()
                .filter_map(|(name, pid)| Some((name.clone(), *pid, process_cpu(*pid)?)))
                .collect(),
        }
    }

    /// (name, CPU spent since the start) of every process still readable.
    pub fn finish(&self) -> Vec<(String, Duration)> {
        self.start
            .iter()
            .filter_map(|(name, pid, t0)| {
                Some((name.clone(), process_cpu(*pid)?.saturating_sub(*t0)))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn own_cpu() -> Option<Duration> {
        process_cpu(std::process::id())
    }

    #[test]
    fn reads_user_and_system_time_after_a_name_with_spaces() {
        let line =
            "4242 (sim robot) (x)) S 1 4242 4242 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 3 0 1 2 3";
        assert_eq!(parse_stat(line, 100.0), Some(Duration::from_secs(3)));
        assert_eq!(parse_stat("4242 (x) S 1 2", 100.0), None);
        assert_eq!(parse_stat("no parenthesis", 100.0), None);
    }

    #[test]
    fn this_process_spends_cpu_while_it_computes() {
        let meter = CpuMeter::start(&[("me".into(), std::process::id())]);
        let before = own_cpu().expect("/proc/self/stat");
        // Compute until the clock of this process moves by 20 ms (ticks are 10 ms), however
        // busy the machine: it must move.
        let t = std::time::Instant::now();
        let mut x = 0u64;
        while own_cpu().unwrap() < before + Duration::from_millis(20) {
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "the CPU time never moved"
            );
            for _ in 0..100_000 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
        let spent = meter.finish();
        assert_eq!(spent[0].0, "me");
        assert!(spent[0].1 >= Duration::from_millis(20), "{spent:?}");
    }
}
