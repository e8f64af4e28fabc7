//! What survives a kill: a real `grove train` process killed with SIGKILL at random moments and
//! resumed with `--resume` until it finishes writes the same records as an uninterrupted run of
//! the same seed and simulation budget (timing columns aside), with no episode duplicated or
//! missing; and sizes and names are refused before anything is allocated.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn grove() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grove"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = support::tmp("reliability", name);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The only run folder under `out`.
fn run_dir(out: &Path) -> PathBuf {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(dirs.len(), 1, "one run folder in {}", out.display());
    dirs.pop().unwrap()
}

/// `episodes.csv` without the wall-clock columns, as rows of fields.
fn records(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let timing = ["wall_s", "search_s", "train_s", "other_s"];
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !timing.contains(&header[i]))
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| f[i].to_string()).collect()
        })
        .collect()
}

#[test]
fn killed_and_resumed_runs_write_what_an_uninterrupted_run_writes() {
    kill_and_resume(1);
}

/// With several actors a checkpoint falls in the middle of episodes: their decisions so far, their
/// states and their trees are in it, so the resumed episodes go on exactly as they would have.
#[test]
fn killed_and_resumed_runs_with_three_actors_write_what_an_uninterrupted_run_writes() {
    kill_and_resume(3);
}

/// Kills a `grove train` with `actors` actors at several moments and resumes it each time; its
/// `episodes.csv` must equal an uninterrupted run's (timing columns aside).
fn kill_and_resume(actors: usize) {
    let base = tmp(&format!("kill-{actors}"));
    let cfg = base.join("fast-checkpoints.toml");
    std::fs::write(&cfg, "checkpoint_every = 1000\ncheckpoint_every_s = 0.3\n").unwrap();
    let args = |out: &Path| {
        let mut c = grove();
        c.args([
            "train",
            "--env",
            "cartpole",
            "--budget",
            "120000sims",
            "--seed",
            "5",
            "--actors",
        ])
        .arg(actors.to_string())
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(out)
        .arg("--quiet");
        c
    };
    let full = base.join("full");
    let status = args(&full).output().unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let want = records(&run_dir(&full));
    assert!(want.len() > 20, "only {} episodes", want.len());

    // Kill at pseudo-random moments (a fixed sequence, so a failure can be rerun), then resume,
    // until a session finishes on its own.
    let killed = base.join("killed");
    let mut child = args(&killed).spawn().unwrap();
    let mut kills = 0;
    let waits_ms = [350u64, 900, 200, 1300, 600];
    loop {
        let wait = waits_ms[kills % waits_ms.len()];
        std::thread::sleep(Duration::from_millis(wait));
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        let dir = run_dir(&killed);
        child = grove()
            .args(["train", "--quiet", "--resume"])
            .arg(&dir)
            .spawn()
            .unwrap();
        if kills >= 6 {
            break;
        }
    }
    let status = child.wait().unwrap();
    assert!(status.success(), "the last session failed");
    assert!(
        kills >= 2,
        "the run finished before it was killed twice ({kills})"
    );
    let got = records(&run_dir(&killed));
    let ids: Vec<&str> = got.iter().map(|r| r[0].as_str()).collect();
    let mut unique = ids.clone();
    unique.dedup();
    assert_eq!(ids.len(), unique.len(), "an episode recorded twice");
    assert_eq!(got.len(), want.len(), "episodes after {kills} kills");
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "episode row {i} after {kills} kills");
    }
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn sizes_and_names_are_refused_before_anything_runs() {
    let out = tmp("sizes");
    let cases: [(&[&str], &str); 5] = [
        (
            &["--hidden", "100000"],
            "net.hidden = 100000 is above the limit",
        ),
        (
            &["--actors", "10000000"],
            "actors = 10000000 is above the limit",
        ),
        (
            &["--threads", "100000"],
            "threads = 100000 is above the limit",
        ),
        (&["--env", "cartpole "], "surrounding whitespace"),
        (
            &[
                "--hidden", "16000", "--actors", "60000", "--n-mcts", "100000",
            ],
            "of memory",
        ),
    ];
    for (extra, want) in cases {
        let started = std::time::Instant::now();
        let o = grove()
            .args(["train", "--budget", "2s", "--quiet", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{extra:?} ran");
        assert!(err.contains(want), "{extra:?}: {err}");
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{extra:?} took long to refuse"
        );
    }
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        0,
        "a refused run left a folder"
    );
    let dry = grove()
        .args(["train", "--env", "acrobot", "--dry-run"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&dry.stdout);
    assert!(dry.status.success());
    assert!(
        text.contains("env = \"acrobot\"") && text.contains("# memory: about"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Two `grove sweep`s started at once on one folder (a resubmitted array while the old tasks
/// still run) split the cells: each cell runs once, and results.csv agrees with the cell folders.
#[test]
fn concurrent_sweeps_on_one_folder_run_every_cell_once() {
    let out = tmp("concurrent");
    let sweep = || {
        grove()
            .args([
                "sweep", "--env", "cartpole", "--n-mcts", "8,16", "--seeds", "2",
            ])
            .args(["--budget", "40000sims", "--jobs", "1", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (sweep(), sweep());
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    for o in [&a, &b] {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let done = |o: &std::process::Output| -> Vec<String> {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .chain(String::from_utf8_lossy(&o.stderr).lines())
            .filter_map(|l| l.strip_prefix("done   "))
            .map(|l| l.split_whitespace().next().unwrap().to_string())
            .collect()
    };
    let (da, db) = (done(&a), done(&b));
    assert!(
        !da.is_empty() && !db.is_empty(),
        "both sweeps should have run cells: {da:?} {db:?}"
    );
    let mut ran: Vec<String> = da.into_iter().chain(db).collect();
    ran.sort();
    let n = ran.len();
    ran.dedup();
    assert_eq!(n, 4, "cells run in total (some twice?): {ran:?}");
    assert_eq!(ran.len(), 4, "distinct cells run: {ran:?}");
    // results.csv against each cell folder's own records.
    let results = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mut lines = results.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (cell_col, episodes_col) = (col("cell"), col("episodes"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4, "{results}");
    for r in rows {
        let cell = out.join("cells").join(r[cell_col]);
        let recorded = std::fs::read_to_string(cell.join("episodes.csv"))
            .unwrap()
            .lines()
            .count()
            - 1;
        assert_eq!(r[episodes_col], recorded.to_string(), "{}", r[cell_col]);
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// A write that fails (here an injected "no space left") keeps the previous file whole, leaves no
/// temporary file, and says that the disk is full; so does a record writer on `/dev/full`.
#[test]
fn a_failed_write_keeps_the_previous_file_and_says_the_disk_is_full() {
    let dir = tmp("diskfull");
    let path = dir.join("checkpoint.json");
    std::fs::write(&path, "{\"good\": true}").unwrap();
    let err = grove::report::write_atomic_with(&path, |f| {
        use std::io::Write;
        f.write_all(b"{\"half")?;
        Err(std::io::Error::from(std::io::ErrorKind::StorageFull))
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("the disk is full"), "{err}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\"good\": true}");
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(left.len(), 1, "a temporary file was left behind");
    if Path::new("/dev/full").exists() {
        let err = grove::report::CsvWriter::open(Path::new("/dev/full"), &["a", "b"], false)
            .and_then(|mut w| w.row(&["1".into(), "2".into()]))
            .map(|_| ())
            .expect_err("writing to /dev/full fails")
            .to_string();
        assert!(err.contains("the disk is full"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Corrupt, truncated and foreign files in a run folder and a sweep folder: every command that
/// reads them fails with an error naming the file, never a panic.
#[test]
fn corrupt_files_give_clear_errors() {
    let base = tmp("corrupt");
    let out = base.join("run");
    let o = grove()
        .args([
            "train", "--env", "cartpole", "--budget", "4000sims", "--quiet", "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let good = run_dir(&out);
    // Each case: the file, what to do to it, the command, and a word the error must contain.
    type Damage = fn(&Path);
    let truncate: Damage = |p| {
        let b = std::fs::read(p).unwrap();
        std::fs::write(p, &b[..b.len() / 2]).unwrap();
    };
    let garbage: Damage = |p| std::fs::write(p, "\u{0}\u{1}not what grove wrote {[").unwrap();
    let foreign: Damage = |p| std::fs::write(p, "{\"model\": \"someone else's\"}").unwrap();
    let nan_weights: Damage = |p| {
        let mut map = candle_core::safetensors::load(p, &candle_core::Device::Cpu).unwrap();
        let w = map.get("l1.weight").unwrap();
        let n = w.elem_count();
        let bad = candle_core::Tensor::from_vec(vec![f32::NAN; n], w.shape(), w.device()).unwrap();
        map.insert("l1.weight".into(), bad);
        candle_core::safetensors::save(&map, p).unwrap();
    };
    let wrong_shape: Damage = |p| {
        let mut map = candle_core::safetensors::load(p, &candle_core::Device::Cpu).unwrap();
        let bad =
            candle_core::Tensor::zeros((3, 3), candle_core::DType::F32, &candle_core::Device::Cpu)
                .unwrap();
        map.insert("l2.weight".into(), bad);
        candle_core::safetensors::save(&map, p).unwrap();
    };
    let cases: [(&str, Damage, &str, &str); 9] = [
        ("checkpoint.json", truncate, "resume", "checkpoint.json"),
        ("checkpoint.json", garbage, "resume", "checkpoint.json"),
        ("checkpoint.json", foreign, "resume", "checkpoint.json"),
        ("checkpoint.safetensors", truncate, "resume", "checkpoint"),
        ("checkpoint.safetensors", wrong_shape, "resume", "l2.weight"),
        ("config.toml", garbage, "resume", "config.toml"),
        (
            "weights.safetensors",
            truncate,
            "eval",
            "weights.safetensors",
        ),
        ("weights.safetensors", nan_weights, "eval", "finite"),
        ("weights.safetensors", wrong_shape, "eval", "l2.weight"),
    ];
    // The counters live in checkpoint.safetensors' header too (the copy a resume reads), so a
    // damaged checkpoint.json alone does not stop a resume...
    let dir = base.join("json-only");
    copy_dir(&good, &dir);
    garbage(&dir.join("checkpoint.json"));
    let o = grove()
        .args(["train", "--quiet", "--resume"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // ... and the checkpoint.json cases below are of a tensor file without that copy (an older
    // run's), where checkpoint.json is what a resume reads.
    let strip_counters = |p: &Path| {
        let map = candle_core::safetensors::load(p, &candle_core::Device::Cpu).unwrap();
        candle_core::safetensors::save(&map, p).unwrap();
    };
    for (i, (file, damage, command, want)) in cases.into_iter().enumerate() {
        let dir = base.join(format!("case{i}"));
        copy_dir(&good, &dir);
        if file == "checkpoint.json" {
            strip_counters(&dir.join("checkpoint.safetensors"));
        }
        damage(&dir.join(file));
        let o = match command {
            "resume" => grove()
                .args(["train", "--quiet", "--resume"])
                .arg(&dir)
                .output(),
            _ => grove()
                .args(["eval"])
                .arg(&dir)
                .args(["--episodes", "2"])
                .output(),
        }
        .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{file} ({i}): {command} succeeded");
        assert!(!err.contains("panicked"), "{file} ({i}): a panic: {err}");
        assert!(
            err.contains("error:") && err.contains(want),
            "{file} ({i}): {err}"
        );
        eprintln!("{file} ({i}, {command}): {}", err.trim());
    }
    // A sweep folder's sweep.toml and results.csv.
    let sweep = base.join("sweep");
    let o = grove()
        .args([
            "sweep", "--env", "cartpole", "--n-mcts", "4", "--seeds", "1",
        ])
        .args(["--budget", "3000sims", "--out"])
        .arg(&sweep)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (file, damage) in [("sweep.toml", garbage), ("results.csv", garbage)] {
        let dir = base.join(format!("sweep-{file}"));
        copy_dir(&sweep, &dir);
        damage(&dir.join(file));
        let o = grove().args(["sweep", "merge"]).arg(&dir).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{file}: a panic: {err}");
        if !o.status.success() {
            assert!(err.contains(file), "{file}: {err}");
        }
    }
    let _ = std::fs::remove_dir_all(&base);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// A run on a real, small disk (a 1.2 MiB tmpfs) that fills up: `grove train` stops with "the disk
/// is full", the last good checkpoint is whole, and once the disk is larger `--resume` finishes
/// the run. Needs root (mount); skipped with a message elsewhere.
#[test]
fn a_run_on_a_full_disk_stops_cleanly_and_resumes_when_there_is_room() {
    let mnt = tmp("tmpfs");
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1200k", "tmpfs"])
        .arg(&mnt)
        .output()
        .is_ok_and(|o| o.status.success());
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    }
    let umount = || {
        let _ = Command::new("umount").arg(&mnt).status();
    };
    let cfg = std::env::temp_dir().join(format!("grove-tmpfs-{}.toml", std::process::id()));
    std::fs::write(
        &cfg,
        "checkpoint_every = 1000\ncheckpoint_every_s = 0.2\nlog_decisions_every = 0\n",
    )
    .unwrap();
    let o = grove()
        .args([
            "train",
            "--env",
            "cartpole",
            "--budget",
            "200000sims",
            "--quiet",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&mnt)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let dir = run_dir(&mnt);
    let resumed = if o.status.success() {
        None
    } else {
        // Room again: the same folder, a larger disk.
        let _ = Command::new("mount")
            .args(["-o", "remount,size=64m"])
            .arg(&mnt)
            .status();
        Some(
            grove()
                .args(["train", "--quiet", "--resume"])
                .arg(&dir)
                .output()
                .unwrap(),
        )
    };
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap_or_default();
    umount();
    let _ = std::fs::remove_file(&cfg);
    assert!(
        !o.status.success(),
        "the run fit in 1.2 MiB; make the disk smaller"
    );
    assert!(err.contains("the disk is full"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let resumed = resumed.unwrap();
    assert!(
        resumed.status.success(),
        "resume after the disk grew: {}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert!(summary.contains("\"simulations\": 200000"), "{summary}");
}
