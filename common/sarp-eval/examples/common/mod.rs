//! Shared argument parsing of the example binaries (they mirror `sarp eval`, which needs the
//! whole workspace to build).

use std::path::PathBuf;

/// The exit status of an example's run: failure, with the error on stderr, or success.
pub fn exit(result: Result<(), String>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[allow(dead_code)] // each example uses part of the shared helpers
pub struct Args {
    pub flags: std::collections::BTreeMap<String, String>,
    pub json: bool,
}

impl Args {
    pub fn parse(known: &[&str]) -> Result<Self, String> {
        let mut flags = std::collections::BTreeMap::new();
        let mut json = false;
        let mut it = std::env::args().skip(1);
        while let Some(a) = it.next() {
            if a == "--json" {
                json = true;
                continue;
            }
            let Some(name) = a.strip_prefix("--") else {
                return Err(format!("unexpected argument {a:?}"));
            };
            if !known.contains(&name) {
                return Err(format!(
                    "unknown flag --{name}; known: --{}",
                    known.join(", --")
                ));
            }
            let v = it.next().ok_or_else(|| format!("--{name} needs a value"))?;
            flags.insert(name.to_string(), v);
        }
        Ok(Self { flags, json })
    }

    pub fn num<T: std::str::FromStr>(&self, name: &str, default: T) -> Result<T, String> {
        match self.flags.get(name) {
            None => Ok(default),
            Some(v) => v
                .parse()
                .map_err(|_| format!("--{name}: {v:?} is not a valid number")),
        }
    }

    pub fn path(&self, name: &str) -> Option<PathBuf> {
        self.flags.get(name).map(PathBuf::from)
    }
}

/// Progress on stderr every 5%.
#[allow(dead_code)]
pub fn progress(label: &'static str) -> impl Fn(usize, usize) + Sync {
    let start = std::time::Instant::now();
    move |done, total| {
        let step = (total / 20).max(1);
        if done % step == 0 || done == total {
            eprintln!(
                "{label}: {done}/{total} trials, {:.0} s",
                start.elapsed().as_secs_f64()
            );
        }
    }
}
