//! What survives a kill: a real `grove train` process killed with SIGKILL at random moments and
//! resumed with `--resume` until it finishes writes the same records as an uninterrupted run of
//! the same seed and simulation budget (timing columns aside), with no episode duplicated or
//! missing; and sizes and names are refused before anything is allocated.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn grove() -> Command {
    Command::new(env!("CARGO_BIN_EXE_grove"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grove-reliability-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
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
    let base = tmp("kill");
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
        ])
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
