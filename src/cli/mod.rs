//! The subcommands of the `ceslam` binary, one file each.

pub mod bench;
pub mod compare;
pub mod diff;
pub mod plot;
pub mod run;
#[cfg(feature = "gpu")]
pub mod shader_report;
pub mod signals;
pub mod study;

/// Largest `--threads` (and `--jobs`, and `--jobs` × `--threads`): more threads than this only
/// cost start-up time and memory.
pub const MAX_THREADS: u64 = 1024;

/// A clap parser for an integer flag taking `lo..=hi`: a negative value or one out of range gets
/// a message naming the rule (clap's own would read `-1` as an unknown flag).
pub fn integer<T>(lo: u64, hi: u64) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync
where
    T: TryFrom<u64>,
{
    move |s: &str| {
        let rule = format!("allowed: an integer from {lo} to {hi}");
        let t = s.trim();
        if t.starts_with('-') && t[1..].chars().all(|c| c.is_ascii_digit()) && t.len() > 1 {
            return Err(format!("a negative number; {rule}"));
        }
        let v: u64 = t.parse().map_err(|_| format!("not an integer; {rule}"))?;
        if !(lo..=hi).contains(&v) {
            return Err(format!("out of range; {rule}"));
        }
        T::try_from(v).map_err(|_| format!("out of range; {rule}"))
    }
}

/// A clap parser for an integer flag that sets configuration key `key`, whose allowed range is
/// `range` (the configuration's own, so the flag and the key say the same rule).
pub fn key_integer(
    key: &'static str,
    range: (u32, u32),
) -> impl Fn(&str) -> Result<u32, String> + Clone + Send + Sync {
    move |s: &str| {
        let (lo, hi) = range;
        let rule = format!("allowed: an integer from {lo} to {hi} (`{key}`)");
        let t = s.trim();
        if t.starts_with('-') && t.len() > 1 && t[1..].chars().all(|c| c.is_ascii_digit()) {
            return Err(format!("a negative number; {rule}"));
        }
        let digits = !t.is_empty() && t.chars().all(|c| c.is_ascii_digit());
        let v: u64 = t.parse().map_err(|_| {
            // All digits but no u64: too large, not malformed.
            let why = if digits {
                "out of range"
            } else {
                "not an integer"
            };
            format!("{why}; {rule}")
        })?;
        if !(u64::from(lo)..=u64::from(hi)).contains(&v) {
            return Err(format!("out of range; {rule}"));
        }
        Ok(v as u32)
    }
}

/// A clap parser for a number flag whose range the configuration checks (it names the key;
/// `rule` is that range, for this parser's own message). Any text Rust reads as an `f64` is
/// taken, so `-inf`, `inf` and `nan` reach it rather than clap reading `-inf` as an unknown
/// flag (the flag also needs `allow_hyphen_values`); a value that is not a finite number, or
/// not a number at all, is refused here naming `rule`.
pub fn number(rule: &'static str) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s: &str| {
        let v: f64 = s
            .trim()
            .parse()
            .map_err(|_| format!("not a number; allowed: {rule}"))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("not a finite number; allowed: {rule}"))
        }
    }
}

/// A clap parser for a named choice (`--cost tuo|tcm`): clap lists `names` in the help and in
/// its error, the library's `FromStr` makes the value (clap stays in the binary).
pub fn choice<T>(names: &'static [&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(names).try_map(|s| s.parse::<T>())
}

/// `-c FILE` and `--set key=value`: where a configuration comes from.
#[derive(clap::Args)]
pub struct ConfigArgs {
    /// Configuration file (TOML); flags and `--set` override its values.
    #[arg(long, short)]
    pub config: Option<std::path::PathBuf>,
    /// Sets one configuration key, dotted (`planner.candidates=500`, `planner.cost=tcm`,
    /// `filter.measurement_sigma[1]=0.01`); repeatable, applied in order after the file and
    /// the named flags.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

impl ConfigArgs {
    /// The file's configuration (or the defaults), before `--set`.
    pub fn file(&self) -> anyhow::Result<ceslam::Config> {
        Ok(match &self.config {
            Some(path) => ceslam::Config::from_file(path)?,
            None => ceslam::Config::default(),
        })
    }

    /// `base` with the `--set` assignments applied, validated.
    pub fn apply(&self, base: &ceslam::Config) -> anyhow::Result<ceslam::Config> {
        Ok(base.with_sets(&self.sets)?)
    }
}

/// `ceslam config`: the effective configuration, in the default file's commented form.
pub fn config(args: &ConfigArgs) -> anyhow::Result<()> {
    let c = args.apply(&args.file()?)?;
    print!("{}", ceslam::config::commented_toml(&c));
    Ok(())
}

/// Prints a time estimate of long work to standard error (also with `--quiet`): after the first
/// unit of work when the rest should take more than 20 s, and then at most every 20 s.
pub struct Estimate {
    start: std::time::Instant,
    last: Option<std::time::Instant>,
    /// What a unit of work is called (`sector`, `run`).
    pub unit: &'static str,
}

impl Estimate {
    /// Starts the clock.
    pub fn new(unit: &'static str) -> Estimate {
        Estimate {
            start: std::time::Instant::now(),
            last: None,
            unit,
        }
    }

    /// `done` of `total` units finished; the line to print, if one is due (the rate so far,
    /// parallel workers included, times the units left).
    pub fn line(&mut self, done: usize, total: usize) -> Option<String> {
        let elapsed = self.start.elapsed().as_secs_f64();
        if done == 0 || done >= total {
            return None;
        }
        let left = elapsed / done as f64 * (total - done) as f64;
        let due = match self.last {
            None => left > 20.0,
            Some(t) => t.elapsed().as_secs_f64() >= 20.0,
        };
        if !due {
            return None;
        }
        self.last = Some(std::time::Instant::now());
        Some(format!(
            "estimate: {done} of {total} {}s done in {}; about {} to go",
            self.unit,
            duration(elapsed),
            duration(left)
        ))
    }
}

/// `42 s`, `3.5 min`, `2.1 h`, `4.0 days`.
pub fn duration(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else if s < 172_800.0 {
        format!("{:.1} h", s / 3600.0)
    } else {
        format!("{:.1} days", s / 86_400.0)
    }
}

/// `ceslam adapters`: every adapter wgpu finds, as the GPU evaluator sees it.
#[cfg(feature = "gpu")]
pub fn adapters() -> anyhow::Result<()> {
    let list = ceslam::eval::gpu::list_adapters()?;
    if list.is_empty() {
        let backends = ceslam::eval::gpu::backends_from_env()?;
        println!("{}", ceslam::eval::gpu::no_adapter_help(backends));
    }
    for (i, a) in list.iter().enumerate() {
        println!("adapter {i}:\n{a}");
    }
    Ok(())
}

/// `ceslam adapters` in a build without the `gpu` feature: an error saying so.
#[cfg(not(feature = "gpu"))]
pub fn adapters() -> anyhow::Result<()> {
    anyhow::bail!("adapters: {}", ceslam::eval::backend::NO_GPU_FEATURE)
}
