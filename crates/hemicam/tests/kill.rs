//! The kill test: `simulate`, `stitch`, `stitch --video` and `demo` are killed with
//! SIGKILL at random moments, into new folders and over an earlier run's, many times.
//! After each kill every final-named file is complete and every output is wholly the old
//! run or wholly the new one: outputs are deterministic, so "wholly the new one" means
//! byte-equal to an uninterrupted run's. The temporaries a killed run leaves are removed by
//! the next run into the same place.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{hemicam, ok, snapshot};

/// The files in which two snapshots differ.
fn differing(a: &BTreeMap<PathBuf, Vec<u8>>, b: &BTreeMap<PathBuf, Vec<u8>>) -> Vec<PathBuf> {
    let mut keys: Vec<&PathBuf> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .cloned()
        .collect()
}

/// The temporaries beside or inside `path` (hidden names hemicam writes under).
fn temporaries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".partial-") || n.contains(".old-") || n.ends_with(".tmp"))
        .collect();
    v.sort();
    v
}

/// A small deterministic generator for the moments of the kills.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Starts `hemicam ARGS` in `d` and kills it with SIGKILL after `after`; returns whether
/// it had already finished.
fn kill_after(d: &Path, args: &[&str], after: Duration) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hemicam"))
        .args(args)
        .current_dir(d)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while start.elapsed() < after {
        if child.try_wait().unwrap().is_some() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.kill();
    child.wait().unwrap();
    false
}

/// How long `hemicam ARGS` takes in `d` uninterrupted.
fn timed(d: &Path, args: &[&str]) -> Duration {
    let t = Instant::now();
    ok(&hemicam(args, d));
    t.elapsed()
}

/// What an output may be after a kill, and how long the uninterrupted run takes.
struct Runs<'a> {
    old: &'a BTreeMap<PathBuf, Vec<u8>>,
    new: &'a BTreeMap<PathBuf, Vec<u8>>,
    took: Duration,
}

/// Kills `args` (which write `out`) `kills` times at random moments up to 1.2 × its
/// uninterrupted time, over an earlier output `old` (or none), and checks each time that
/// `out` is wholly `old` or wholly `new`. Returns how many kills hit a running process.
fn kill_many(
    d: &Path,
    args: &[&str],
    out: &str,
    Runs { old, new, took }: Runs,
    kills: usize,
    rng: &mut Lcg,
    restore: &dyn Fn(),
) -> usize {
    let mut hit = 0;
    for i in 0..kills {
        restore();
        let after = took.mul_f64(1.2 * rng.next());
        let finished = kill_after(d, args, after);
        hit += usize::from(!finished);
        let now = snapshot(&d.join(out));
        assert!(
            now == *old || now == *new,
            "{args:?} killed after {after:?} (kill {i}): {out} is neither the old run ({} files) nor the new one ({} files) but {} files",
            old.len(),
            new.len(),
            now.len()
        );
    }
    hit
}

#[test]
fn killed_runs_leave_the_old_output_or_the_new_one_never_a_mix() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    common::rig_and_renders(d, "frames", &[]);
    let mut rng = Lcg(2026);

    // simulate over an earlier run's folder: old = one camera, new = all seven with truth.
    let old_sim = |out: &str| common::quick_renders(d, out, &["--cameras", "0"]);
    old_sim("ref-old");
    let sim = |out: &'static str| {
        [
            "simulate",
            "--rig",
            "rig.toml",
            "--samples",
            "2",
            "--truth-width",
            "512",
            "--out",
            out,
        ]
    };
    let took = timed(d, &sim("ref-new"));
    let (old, new) = (snapshot(&d.join("ref-old")), snapshot(&d.join("ref-new")));
    assert_ne!(old, new);
    let restore_sim = || {
        if snapshot(&d.join("s")) != old {
            let _ = std::fs::remove_dir_all(d.join("s"));
            old_sim("s");
        }
    };
    let hit = kill_many(
        d,
        &sim("s"),
        "s",
        Runs {
            old: &old,
            new: &new,
            took,
        },
        12,
        &mut rng,
        &restore_sim,
    );
    assert!(hit >= 6, "only {hit} of 12 kills hit a running simulate");
    // Into a new folder: missing or complete.
    let missing = BTreeMap::new();
    let clear = || {
        let _ = std::fs::remove_dir_all(d.join("n"));
    };
    kill_many(
        d,
        &sim("n"),
        "n",
        Runs {
            old: &missing,
            new: &new,
            took,
        },
        6,
        &mut rng,
        &clear,
    );

    // stitch to one file over an earlier panorama.
    let st = |out: &'static str, width: &'static str| {
        [
            "stitch", "--rig", "rig.toml", "--frames", "frames", "--width", width, "--out", out,
        ]
    };
    ok(&hemicam(&st("ref-old.png", "1000"), d));
    let took = timed(d, &st("ref-new.png", "2400"));
    let (png_old, png_new) = (
        snapshot(&d.join("ref-old.png")),
        snapshot(&d.join("ref-new.png")),
    );
    let restore_png = || {
        std::fs::copy(d.join("ref-old.png"), d.join("p.png")).unwrap();
    };
    kill_many(
        d,
        &st("p.png", "2400"),
        "p.png",
        Runs {
            old: &png_old,
            new: &png_new,
            took,
        },
        10,
        &mut rng,
        &restore_png,
    );

    // stitch --video into a new folder: the frames there are complete and the new run's.
    let video = |out: &'static str| {
        [
            "stitch",
            "--rig",
            "rig.toml",
            "--video",
            "sim:lobby",
            "--max-frames",
            "6",
            "--width",
            "720",
            "--out",
            out,
        ]
    };
    let took = timed(d, &video("ref-video"));
    let reference = snapshot(&d.join("ref-video"));
    assert_eq!(reference.len(), 6);
    for i in 0..6 {
        let _ = std::fs::remove_dir_all(d.join("v"));
        let after = took.mul_f64(1.2 * rng.next());
        kill_after(d, &video("v"), after);
        for (name, bytes) in snapshot(&d.join("v")) {
            if name.to_string_lossy().ends_with(".tmp") {
                continue;
            }
            assert_eq!(
                reference.get(&name),
                Some(&bytes),
                "kill {i} after {after:?}: {} is not the uninterrupted run's",
                name.display()
            );
        }
    }

    // demo --quick into a new folder: killed early, the folder does not appear.
    for i in 0..2 {
        let after = Duration::from_secs_f64(1.0 + 8.0 * rng.next());
        let finished = kill_after(d, &["demo", "--quick", "--out", "demo"], after);
        assert!(!finished, "the quick demo finished within {after:?}");
        assert!(
            !d.join("demo").exists(),
            "kill {i}: a partial demo folder appeared"
        );
    }

    // What the killed runs left (staging folders, temporaries) goes with the next run into
    // the same place.
    ok(&hemicam(&sim("s"), d));
    ok(&hemicam(&sim("n"), d));
    ok(&hemicam(&st("p.png", "2400"), d));
    let left = temporaries(d);
    assert!(
        left.iter().all(|n| n.starts_with(".demo.")),
        "left behind: {left:?}"
    );
    assert_eq!(
        differing(&snapshot(&d.join("s")), &new),
        Vec::<PathBuf>::new()
    );
    assert!(snapshot(&d.join("p.png")) == png_new);
}
