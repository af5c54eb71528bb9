//! A coverage-less fuzzer that runs on stable Rust: seeded byte mutation of real inputs,
//! structure-aware generation through [`arbitrary`], and outcome feedback.
//!
//! cargo-fuzz (libFuzzer) needs a nightly toolchain for its sanitizer-coverage
//! instrumentation; this workspace builds with stable only. So every [`Target`] is, like a
//! `fuzz_target!`, a function of one byte string (structure-aware targets read their
//! structure from the bytes with [`arbitrary::Unstructured`]), and [`run`] drives it:
//!
//! - the corpus starts from real inputs (the shared fixtures, frames encoded by the code)
//!   and grows by **outcome feedback**: an input whose outcome label (`ok:...`, or the
//!   error's kind with numbers and quoted text blanked) is new joins the corpus. It is a
//!   poor man's coverage signal, but it drives mutations past the first check;
//! - each execution runs under `catch_unwind`; a panic is a crash, and its input is saved
//!   under `target/fuzz-crashes/<target>-<hash>.bin` (replay with
//!   `FARSIGHT_FUZZ_REPLAY=<file> cargo bench -p farsight-tests --bench fuzz`);
//! - with [`CountingAlloc`] installed as the global allocator, every execution's peak heap
//!   is measured against the target's budget, and a single allocation over the target's
//!   cap is refused (the input is saved first): a declared huge length must not be
//!   believed;
//! - an execution slower than the target's time bound is saved as well.
//!
//! `tests/benches/fuzz.rs` runs every target for `FARSIGHT_FUZZ_SECONDS` (default 30) and
//! `tests/tests/fuzz_smoke.rs` runs a fixed number of seeded executions of each.

pub mod targets;

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Once;
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use arbitrary::Unstructured;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The outcome label of one execution: starting with `ok` when the input decoded (the seeds
/// must), else naming the error's kind, with its message normalised by [`label`].
pub type Outcome = String;

/// A structure-aware input built from random bytes.
pub type Generator = fn(&mut Unstructured<'_>) -> arbitrary::Result<Vec<u8>>;

/// The code under test, on one input.
pub type Exec = Box<dyn FnMut(&[u8]) -> Outcome>;

/// What a target is and how to feed it.
pub struct Target {
    /// Name, used in reports and crash file names.
    pub name: &'static str,
    /// Real inputs the corpus starts from; each is run once as is first.
    pub seeds: Vec<Vec<u8>>,
    /// Tokens spliced in by the mutator (format magic, huge length headers).
    pub dict: Vec<Vec<u8>>,
    /// A structure-aware input built from random bytes, if the target has one.
    pub generate: Option<Generator>,
    /// A repair applied after mutating (e.g. recomputing PNG chunk checksums), so that a
    /// share of the mutants gets past integrity checks; it is applied to half of them.
    pub repair: Option<fn(&mut [u8])>,
    /// The code under test.
    pub exec: Exec,
    /// A single allocation larger than this is a runaway: refused, input saved.
    pub alloc_cap: usize,
    /// A peak heap above this in one execution is a finding.
    pub peak_budget: usize,
    /// An execution slower than this is a finding.
    pub slow: Duration,
    /// Largest input the mutator makes.
    pub max_len: usize,
}

/// How long, or how many executions, to fuzz a target for (whichever ends first).
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Wall time, seeds included.
    pub time: Duration,
    /// Executions, seeds included.
    pub max_execs: u64,
}

/// Something wrong that an execution showed.
#[derive(Debug, Clone)]
pub struct Finding {
    /// `panic`, `runaway-alloc`, `over-memory-budget` or `slow`.
    pub kind: &'static str,
    /// The panic message and location, or the measured size or time.
    pub detail: String,
    /// The saved input.
    pub input: PathBuf,
    /// How many executions showed the same finding.
    pub count: u64,
}

/// What a run of one target did.
#[derive(Debug, Clone)]
pub struct Report {
    /// Target name.
    pub name: &'static str,
    /// Executions, seeds included.
    pub execs: u64,
    /// Wall time.
    pub elapsed: Duration,
    /// Executions per outcome label.
    pub outcomes: BTreeMap<Outcome, u64>,
    /// Distinct findings (crashes first).
    pub findings: Vec<Finding>,
    /// Slowest execution.
    pub slowest: Duration,
    /// Largest per-execution peak heap (0 without [`CountingAlloc`]).
    pub max_peak: usize,
    /// Corpus size at the end (seeds included).
    pub corpus: usize,
    /// How many seeds did not decode as `ok`.
    pub failing_seeds: Vec<(usize, Outcome)>,
}

impl Report {
    /// Executions that panicked.
    pub fn crashes(&self) -> u64 {
        self.findings
            .iter()
            .filter(|f| f.kind == "panic" || f.kind == "runaway-alloc")
            .map(|f| f.count)
            .sum()
    }

    /// Execution rate.
    pub fn execs_per_second(&self) -> f64 {
        self.execs as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }

    /// The report as a few lines of text.
    pub fn render(&self) -> String {
        let mut out = format!(
            "{:<12} {:>8} execs  {:>9.1} exec/s  {:>3} outcomes  {} crashes  {} findings  \
             corpus {}  slowest {:.1} ms  peak heap {:.1} MiB\n",
            self.name,
            self.execs,
            self.execs_per_second(),
            self.outcomes.len(),
            self.crashes(),
            self.findings.len(),
            self.corpus,
            self.slowest.as_secs_f64() * 1e3,
            self.max_peak as f64 / (1 << 20) as f64,
        );
        let mut outcomes: Vec<_> = self.outcomes.iter().collect();
        outcomes.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        let shown = std::env::var("FARSIGHT_FUZZ_OUTCOMES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(12);
        for (label, n) in outcomes.iter().take(shown) {
            out += &format!("    {n:>8}  {label}\n");
        }
        if outcomes.len() > shown {
            out += &format!("    ({} more outcomes)\n", outcomes.len() - shown);
        }
        for (i, outcome) in &self.failing_seeds {
            out += &format!("    seed {i} did not decode: {outcome}\n");
        }
        for f in &self.findings {
            out += &format!(
                "    FINDING {} x{}: {} (input {})\n",
                f.kind,
                f.count,
                f.detail,
                f.input.display()
            );
        }
        out
    }
}

/// Normalises an error message into an outcome label: digits become `N`, text in
/// backticks or double quotes becomes `_` (a quote closes only before a delimiter, since
/// the quoted text is often the fuzzer's own bytes), other characters than printable
/// ASCII are dropped, and it is cut at 90 characters, so that labels name kinds of errors
/// rather than values.
pub fn label(prefix: &str, message: &str) -> Outcome {
    let mut out = String::with_capacity(prefix.len() + 2 + message.len().min(90));
    out.push_str(prefix);
    out.push_str(": ");
    let mut quote: Option<char> = None;
    let mut last_digit = false;
    let mut chars = message.chars().peekable();
    while let Some(c) = chars.next() {
        if out.len() >= prefix.len() + 92 {
            break;
        }
        match quote {
            Some(q) if c == q => {
                let next = chars.peek().copied();
                if next.is_none_or(|n| " ,.;:)]}\n".contains(n)) {
                    quote = None;
                    out.push(c);
                }
            }
            Some(_) => {}
            None if c == '`' || c == '"' => {
                quote = Some(c);
                out.push(c);
                out.push('_');
            }
            None if c.is_ascii_digit() && !last_digit => out.push('N'),
            None if c.is_ascii_digit() => {}
            None if c == ' ' || c.is_ascii_graphic() => out.push(c),
            None => {}
        }
        last_digit = c.is_ascii_digit();
    }
    out
}

// ---------------------------------------------------------------------------------------
// The counting allocator.

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// 0: no cap.
static CAP: AtomicUsize = AtomicUsize::new(0);
static RUNAWAY: AtomicUsize = AtomicUsize::new(0);
static INPUT_PTR: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
static INPUT_LEN: AtomicUsize = AtomicUsize::new(0);
static INPUT_TARGET: AtomicPtr<&'static str> = AtomicPtr::new(std::ptr::null_mut());
static IN_RUNAWAY: AtomicBool = AtomicBool::new(false);

/// A global allocator over [`System`] that counts live and peak heap bytes and refuses
/// single allocations over the running target's cap (saving the input first). Install it
/// in a fuzzing binary with `#[global_allocator] static A: CountingAlloc = CountingAlloc;`.
/// The counts are process-wide, so only one target should run at a time.
pub struct CountingAlloc;

impl CountingAlloc {
    fn admit(size: usize) -> bool {
        let cap = CAP.load(Ordering::Relaxed);
        if cap != 0 && size > cap && !IN_RUNAWAY.swap(true, Ordering::SeqCst) {
            RUNAWAY.store(size, Ordering::SeqCst);
            save_running_input("runaway");
            IN_RUNAWAY.store(false, Ordering::SeqCst);
            return false;
        }
        true
    }

    fn grew(size: usize) {
        let now = CURRENT.fetch_add(size, Ordering::Relaxed) + size;
        PEAK.fetch_max(now, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded to `System` with the same layout; the bookkeeping is
// atomics only (and, on a refused allocation, a file write whose own allocations re-enter
// here with the refusal switched off by `IN_RUNAWAY`).
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !Self::admit(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's layout contract is passed on unchanged.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            Self::grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !Self::admit(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: as in `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            Self::grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout` (every path above).
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > layout.size() && !Self::admit(new_size) {
            return std::ptr::null_mut();
        }
        // SAFETY: as in `dealloc`; `new_size` is the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                Self::grew(new_size - layout.size());
            } else {
                CURRENT.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

/// True when [`CountingAlloc`] is this process's allocator (it has counted something).
pub fn counting() -> bool {
    CURRENT.load(Ordering::Relaxed) > 0
}

/// Where crash inputs go: `$CARGO_TARGET_DIR/fuzz-crashes`, else the workspace's
/// `target/fuzz-crashes`.
pub fn crash_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"));
    target.join("fuzz-crashes")
}

fn hash(bytes: &[u8]) -> u64 {
    // FNV-1a: stable across runs and Rust versions, unlike `DefaultHasher`.
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Saves `input` of `target` as `<dir>/<target>-<hash>.bin`.
pub fn save_input(dir: &Path, target: &str, input: &[u8]) -> PathBuf {
    let path = dir.join(format!("{target}-{:016x}.bin", hash(input)));
    let _ = std::fs::create_dir_all(dir);
    if let Err(e) = std::fs::write(&path, input) {
        eprintln!("could not save {}: {e}", path.display());
    }
    path
}

/// Saves the input running now (called from the allocator, before a refused allocation).
fn save_running_input(_why: &str) {
    let ptr = INPUT_PTR.load(Ordering::SeqCst);
    let target = INPUT_TARGET.load(Ordering::SeqCst);
    if ptr.is_null() || target.is_null() {
        return;
    }
    let len = INPUT_LEN.load(Ordering::SeqCst);
    // SAFETY: `execute` publishes the input's pointer and length for exactly the duration
    // of the execution, which is still running (we are inside one of its allocations), and
    // the target name is a `&'static str` kept alive by `execute`'s frame.
    let (input, name) = unsafe { (std::slice::from_raw_parts(ptr, len), *target) };
    save_input(&crash_dir(), name, input);
}

// ---------------------------------------------------------------------------------------
// Panics.

thread_local! {
    static LAST_PANIC: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

static QUIET: Once = Once::new();

/// Replaces the panic hook, once per process, by one that keeps the message and location
/// for the report instead of printing them (the fuzzer expects panics by the thousand).
/// Panics on other threads are kept the same way.
pub fn quiet_panics() {
    QUIET.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            let message = info
                .payload()
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| info.payload().downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(non-string panic payload)".into());
            let at = info
                .location()
                .map(|l| format!(" at {}:{}", l.file(), l.line()))
                .unwrap_or_default();
            LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{message}{at}")));
        }));
    });
}

// ---------------------------------------------------------------------------------------
// The mutator.

const INTERESTING_8: [u8; 9] = [0, 1, 2, 0x7f, 0x80, 0xfe, 0xff, 0x10, 0x40];
const INTERESTING_32: [u32; 10] = [
    0,
    1,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0xffff,
    0x1_0000,
    0x00ff_ffff,
    4096,
    0x4000_0000,
];

/// Applies 1 to 4 stacked mutations to `data`.
fn mutate(rng: &mut ChaCha8Rng, data: &mut Vec<u8>, corpus: &[Vec<u8>], dict: &[Vec<u8>]) {
    let rounds = 1 + rng.random_range(0..4);
    for _ in 0..rounds {
        let len = data.len();
        let at = |rng: &mut ChaCha8Rng| {
            if len == 0 {
                0
            } else {
                rng.random_range(0..len)
            }
        };
        match rng.random_range(0..12) {
            0 if len > 0 => {
                let i = at(rng);
                data[i] ^= 1 << rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = at(rng);
                data[i] = if rng.random_bool(0.5) {
                    INTERESTING_8[rng.random_range(0..INTERESTING_8.len())]
                } else {
                    rng.random()
                };
            }
            2 if len > 0 => {
                let i = at(rng);
                data[i] = data[i].wrapping_add(
                    rng.random_range(1..=16u8)
                        .wrapping_mul(if rng.random_bool(0.5) { 1 } else { 255 }),
                );
            }
            3 => {
                // Truncate: near the end more often, as a cut-off transfer would.
                let keep = if rng.random_bool(0.5) {
                    len.saturating_sub(rng.random_range(1..=64))
                } else {
                    at(rng)
                };
                data.truncate(keep);
            }
            4 if !corpus.is_empty() => {
                // Splice a piece of another input in, inserted or overwriting.
                let other = &corpus[rng.random_range(0..corpus.len())];
                if !other.is_empty() {
                    let from = rng.random_range(0..other.len());
                    let n = rng.random_range(1..=(other.len() - from).min(4096));
                    let piece = other[from..from + n].to_vec();
                    let i = at(rng);
                    if rng.random_bool(0.5) {
                        data.splice(i..i, piece);
                    } else {
                        let end = (i + n).min(len);
                        data.splice(i..end, piece);
                    }
                }
            }
            5 | 6 if len > 0 => {
                // A huge or boundary length, 1, 2, 4 or 8 bytes, either byte order.
                let width = [1, 2, 4, 8][rng.random_range(0..4)];
                let value: u64 = match rng.random_range(0..3) {
                    0 => INTERESTING_32[rng.random_range(0..INTERESTING_32.len())] as u64,
                    1 => (len as u64).wrapping_add(rng.random_range(0..16)),
                    _ => u64::MAX >> rng.random_range(0..40),
                };
                let le = rng.random_bool(0.5);
                let bytes = if le {
                    value.to_le_bytes()
                } else {
                    value.to_be_bytes()
                };
                let bytes: &[u8] = if le {
                    &bytes[..width]
                } else {
                    &bytes[8 - width..]
                };
                let i = at(rng);
                let end = (i + width).min(len);
                data.splice(i..end, bytes[..end - i].iter().copied());
            }
            7 if !dict.is_empty() => {
                let token = dict[rng.random_range(0..dict.len())].clone();
                let i = at(rng);
                if rng.random_bool(0.5) {
                    data.splice(i..i, token);
                } else {
                    let end = (i + token.len()).min(len);
                    data.splice(i..end, token);
                }
            }
            8 if len > 1 => {
                let i = at(rng);
                let n = rng.random_range(1..=(len - i).min(512));
                data.drain(i..i + n);
            }
            9 if len > 1 => {
                let i = at(rng);
                let n = rng.random_range(1..=(len - i).min(512));
                let piece = data[i..i + n].to_vec();
                let j = at(rng);
                data.splice(j..j, piece);
            }
            _ => {
                let n = rng.random_range(1..=16);
                let piece: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                let i = at(rng);
                data.splice(i..i, piece);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// The runner.

/// Runs `target` within `budget`, from the random seed `seed`; crash inputs go to
/// `crash_dir`.
pub fn run(target: &mut Target, budget: Budget, seed: u64, crash_dir: &Path) -> Report {
    quiet_panics();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ hash(target.name.as_bytes()));
    let start = Instant::now();
    let mut report = Report {
        name: target.name,
        execs: 0,
        elapsed: Duration::ZERO,
        outcomes: BTreeMap::new(),
        findings: Vec::new(),
        slowest: Duration::ZERO,
        max_peak: 0,
        corpus: 0,
        failing_seeds: Vec::new(),
    };
    let mut corpus: Vec<Vec<u8>> = target.seeds.clone();
    let seeds = corpus.len();
    const MAX_CORPUS: usize = 512;
    let mut next_seed = 0;
    let mut scratch = Vec::new();
    let done = |report: &Report| report.execs >= budget.max_execs || start.elapsed() >= budget.time;
    while !done(&report) {
        let input: Vec<u8> = if next_seed < seeds {
            next_seed += 1;
            corpus[next_seed - 1].clone()
        } else if target.generate.is_some() && rng.random_bool(0.25) {
            let n = rng.random_range(16..4096);
            scratch.clear();
            scratch.extend((0..n).map(|_| rng.random::<u8>()));
            let generate = target.generate.expect("checked");
            match generate(&mut Unstructured::new(&scratch)) {
                Ok(input) => input,
                Err(_) => continue,
            }
        } else {
            let mut input = corpus[rng.random_range(0..corpus.len())].clone();
            mutate(&mut rng, &mut input, &corpus, &target.dict);
            input.truncate(target.max_len);
            if let Some(repair) = target.repair
                && rng.random_bool(0.5)
            {
                repair(&mut input);
            }
            input
        };
        let Executed {
            outcome,
            took,
            peak,
            runaway,
        } = execute(target, &input);
        report.execs += 1;
        report.slowest = report.slowest.max(took);
        report.max_peak = report.max_peak.max(peak);
        let mut finding = |kind: &'static str, detail: String, key: String| {
            if let Some(f) = report
                .findings
                .iter_mut()
                .find(|f| f.kind == kind && label("", &f.detail) == key)
            {
                f.count += 1;
                return;
            }
            let input = save_input(crash_dir, target.name, &input);
            report.findings.push(Finding {
                kind,
                detail,
                input,
                count: 1,
            });
        };
        let outcome = match outcome {
            Ok(outcome) => outcome,
            Err(message) => {
                let key = label("", &message);
                finding("panic", message, key);
                "PANIC".into()
            }
        };
        if let Some(size) = runaway {
            let detail = format!("a single allocation of {size} bytes requested ({outcome})");
            finding("runaway-alloc", detail, label("", "runaway"));
        }
        if peak > target.peak_budget {
            let detail = format!(
                "peak heap {:.1} MiB over the budget of {:.1} MiB ({outcome})",
                peak as f64 / (1 << 20) as f64,
                target.peak_budget as f64 / (1 << 20) as f64
            );
            finding("over-memory-budget", detail, label("", "memory"));
        }
        if took > target.slow {
            let detail = format!("{:.0} ms ({outcome})", took.as_secs_f64() * 1e3);
            finding("slow", detail, label("", "slow"));
        }
        if report.execs as usize <= seeds && !outcome.starts_with("ok") {
            report
                .failing_seeds
                .push((report.execs as usize - 1, outcome.clone()));
        }
        let count = report.outcomes.entry(outcome).or_insert(0);
        *count += 1;
        if *count == 1 && report.execs as usize > seeds {
            // A new outcome: keep the input that reached it.
            if corpus.len() < MAX_CORPUS {
                corpus.push(input);
            } else {
                let i = rng.random_range(seeds..MAX_CORPUS);
                corpus[i] = input;
            }
        }
    }
    report.elapsed = start.elapsed();
    report.corpus = corpus.len();
    report.findings.sort_by_key(|f| f.kind != "panic");
    report
}

/// What one execution showed.
struct Executed {
    /// The outcome, or the panic message.
    outcome: Result<Outcome, String>,
    took: Duration,
    /// Peak heap above the start.
    peak: usize,
    /// The size of a refused runaway allocation.
    runaway: Option<usize>,
}

fn execute(target: &mut Target, input: &[u8]) -> Executed {
    let name: &'static str = target.name;
    let name_ref: &&'static str = &name;
    INPUT_PTR.store(input.as_ptr() as *mut u8, Ordering::SeqCst);
    INPUT_LEN.store(input.len(), Ordering::SeqCst);
    INPUT_TARGET.store(name_ref as *const &'static str as *mut _, Ordering::SeqCst);
    RUNAWAY.store(0, Ordering::SeqCst);
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    CAP.store(target.alloc_cap, Ordering::SeqCst);
    LAST_PANIC.with(|p| p.borrow_mut().take());
    let started = Instant::now();
    let result = catch_unwind(AssertUnwindSafe(|| (target.exec)(input)));
    let took = started.elapsed();
    CAP.store(0, Ordering::SeqCst);
    INPUT_TARGET.store(std::ptr::null_mut(), Ordering::SeqCst);
    INPUT_PTR.store(std::ptr::null_mut(), Ordering::SeqCst);
    let peak = PEAK.load(Ordering::Relaxed).saturating_sub(base);
    let runaway = match RUNAWAY.load(Ordering::SeqCst) {
        0 => None,
        n => Some(n),
    };
    let result = result.map_err(|_| {
        LAST_PANIC
            .with(|p| p.borrow_mut().take())
            .unwrap_or_else(|| "panic (message not captured)".into())
    });
    Executed {
        outcome: result,
        took,
        peak,
        runaway,
    }
}

/// Runs the target a crash file names (`<target>-<hash>.bin`) once on it, with panics
/// printed as usual.
pub fn replay(targets: &mut [Target], file: &Path) -> Result<Outcome, String> {
    let stem = file
        .file_name()
        .and_then(|s| s.to_str())
        .ok_or("the file name is not UTF-8")?;
    let target = targets
        .iter_mut()
        .find(|t| stem.starts_with(&format!("{}-", t.name)))
        .ok_or_else(|| format!("{stem} names no target"))?;
    let input = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    Ok((target.exec)(&input))
}
