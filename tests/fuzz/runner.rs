//! The fuzz loop of one target: the committed regressions and seeds first, then mutated seeds for
//! `FUZZ_SECONDS` (default 2) seconds. Every input runs under `catch_unwind`; a panic, or an input slower
//! than `FUZZ_SLOW_SECONDS` (default 5, a hang), is a failure whose input is written to
//! `out/fuzz/crashes/TARGET/` to be committed under `tests/fuzz/regressions/TARGET/`.

use super::case::{self, Case};
use super::mutate;
use refpose::geometry::rotation::SplitMix64;
use std::cell::{Cell, RefCell};
use std::collections::BTreeSet;
use std::io::{Seek, Write};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What a target's calls gave: any `Ok` or `Err` is fine, only panics and hangs are failures.
pub(crate) type Outcome = Result<(), Box<dyn std::error::Error>>;

/// A named entry point fed one case at a time.
pub(crate) struct Target {
    pub(crate) name: &'static str,
    pub(crate) run: fn(&Case) -> Outcome,
}

pub(crate) fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub(crate) fn corpus_dir(target: &str) -> PathBuf {
    repo().join("tests/fuzz/corpus").join(target)
}

fn env_seconds(name: &str, default: f64) -> Duration {
    let s = std::env::var(name).ok().and_then(|v| v.parse::<f64>().ok());
    Duration::from_secs_f64(s.unwrap_or(default).max(0.0))
}

thread_local! {
    /// Whether a panic on this thread is an input's (recorded) or the harness's own (printed as usual).
    static CATCHING: Cell<bool> = const { Cell::new(false) };
    /// The last caught panic's message and location.
    static PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Keeps the default hook's output for the harness's own panics; inputs' panics are recorded instead of
/// printed, since the report names each one once with its input.
fn install_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !CATCHING.get() {
                return default(info);
            }
            let payload = info.payload();
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a non-string panic".into());
            let at = info.location().map(|l| l.to_string()).unwrap_or_default();
            PANIC.set(Some(format!("panicked at {at}: {message}")));
        }));
    });
}

/// Why an input failed; `key` groups inputs that fail the same way (the panic's location).
struct Failure {
    key: String,
    what: String,
}

enum Verdict {
    Ok,
    Err(String),
    Failed(Failure),
}

fn run_one(target: &Target, case: &Case, slow: Duration) -> Verdict {
    CATCHING.set(true);
    let start = Instant::now();
    let result = catch_unwind(AssertUnwindSafe(|| (target.run)(case)));
    CATCHING.set(false);
    let took = start.elapsed();
    match result {
        Err(_) => {
            let what = PANIC.take().unwrap_or_else(|| "panicked".into());
            let key = what.split(": ").next().unwrap_or_default().to_owned();
            Verdict::Failed(Failure { key, what })
        }
        Ok(_) if took > slow => Verdict::Failed(Failure {
            key: "slow".into(),
            what: format!("took {took:.1?}, more than {slow:?}: a hang"),
        }),
        Ok(Ok(())) => Verdict::Ok,
        Ok(Err(e)) => Verdict::Err(e.to_string()),
    }
}

/// The input being run, rewritten before each run: where the process aborts (an allocation past
/// `ulimit -v`, a stack overflow) it is left in `out/fuzz/last/TARGET.case`.
struct LastInput {
    path: PathBuf,
    file: std::fs::File,
}

impl LastInput {
    fn create(target: &str) -> Self {
        let path = repo().join("out/fuzz/last").join(format!("{target}.case"));
        std::fs::create_dir_all(path.parent().expect("has a parent")).expect("out/fuzz/last");
        let file = std::fs::File::create(&path).expect("last input file");
        Self { path, file }
    }

    fn record(&mut self, case: &Case) {
        let bytes = case.encode();
        self.file.rewind().expect("rewind");
        self.file.write_all(&bytes).expect("write");
        self.file.set_len(bytes.len() as u64).expect("truncate");
    }

    /// The run finished: nothing was left unfinished.
    fn finish(self) {
        drop(self.file);
        std::fs::remove_file(&self.path).ok();
    }
}

fn report(target: &str, failure: &Failure, origin: &str, case: &Case, saved: &Path) -> String {
    let mut out = format!(
        "FUZZ FAILURE target={target} {origin}\n  {}\n  input: {}\n",
        failure.what,
        saved.display()
    );
    for (name, bytes) in &case.parts {
        out += &format!("  part {name} ({} bytes):\n", bytes.len());
        for line in case::hex_dump(bytes, 256).lines() {
            out += &format!("    {line}\n");
        }
    }
    out
}

/// A new failure's input, written where it can be committed from.
fn save_crash(target: &str, case: &Case) -> PathBuf {
    let dir = repo().join("out/fuzz/crashes").join(target);
    std::fs::create_dir_all(&dir).expect("out/fuzz/crashes");
    let path = dir.join(format!("{}.case", case.digest()));
    std::fs::write(&path, case.encode()).expect("write crash");
    path
}

/// Runs `target`'s regressions, its seeds, and mutated seeds for the time budget; panics with the
/// report of every distinct failure.
pub(crate) fn fuzz(target: &Target) {
    install_hook();
    let slow = env_seconds("FUZZ_SLOW_SECONDS", 5.0);
    let regressions = case::load_dir(&repo().join("tests/fuzz/regressions").join(target.name));
    let corpus = case::load_dir(&corpus_dir(target.name));
    assert!(
        !corpus.is_empty(),
        "no seeds in {}: run tests/fuzz.sh seeds",
        corpus_dir(target.name).display()
    );
    let mut last = LastInput::create(target.name);
    let mut reports = Vec::new();
    for (path, case) in &regressions {
        last.record(case);
        if let Verdict::Failed(f) = run_one(target, case, slow) {
            reports.push(report(target.name, &f, "(committed input)", case, path));
        }
    }
    // A seed the API refuses would keep the mutations shallow: seeds must pass every call.
    for (path, case) in &corpus {
        last.record(case);
        let failure = match run_one(target, case, slow) {
            Verdict::Ok => continue,
            Verdict::Err(e) => Failure {
                key: "seed".into(),
                what: format!("the seed is refused: {e}"),
            },
            Verdict::Failed(f) => f,
        };
        reports.push(report(target.name, &failure, "(seed)", case, path));
    }
    let seeds: Vec<Case> = corpus.into_iter().map(|(_, c)| c).collect();
    let base = std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or_else(|| case::fnv1a(target.name.as_bytes()));
    let budget = env_seconds("FUZZ_SECONDS", 2.0);
    let (start, mut counts) = (Instant::now(), [0usize; 2]);
    let mut failing = BTreeSet::new();
    let mut inputs = 0u64;
    while start.elapsed() < budget {
        // Each input has its own seed, so that one is remade from the seed alone.
        let seed = base ^ inputs.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        inputs += 1;
        let case = mutate::mutated(&seeds, &mut SplitMix64::new(seed));
        last.record(&case);
        match run_one(target, &case, slow) {
            Verdict::Ok => counts[0] += 1,
            Verdict::Err(_) => counts[1] += 1,
            Verdict::Failed(f) => {
                if failing.insert(f.key.clone()) {
                    let saved = save_crash(target.name, &case);
                    reports.push(report(
                        target.name,
                        &f,
                        &format!("seed={seed}"),
                        &case,
                        &saved,
                    ));
                }
            }
        }
    }
    last.finish();
    println!(
        "fuzz {}: {} regressions, {} seeds, {inputs} mutated inputs in {:.1?} ({} Ok, {} Err), {} failures",
        target.name,
        regressions.len(),
        seeds.len(),
        start.elapsed(),
        counts[0],
        counts[1],
        reports.len()
    );
    assert!(reports.is_empty(), "\n{}", reports.join("\n"));
}
