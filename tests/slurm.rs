//! A sweep as a Slurm job array on a real single-node cluster (docs/sweep.md): the array is
//! submitted, one task is cancelled mid-cell with `scancel`, the array is resubmitted and merged
//! after it (`--dependency=afterany`); every cell is in results.csv once and no finished cell
//! runs twice (`tests/slurm/array.sh`). It runs where `GROVE_SLURM=1`: `.ci/run` installs Slurm
//! and munge, starts the cluster (`tests/slurm/cluster-up.sh`) and sets it; elsewhere it says it
//! was skipped.

#[test]
fn a_sweep_runs_as_a_slurm_array_with_a_cancelled_task_resubmitted() {
    if std::env::var_os("GROVE_SLURM").is_none() {
        eprintln!(
            "skipped: GROVE_SLURM is not set (.ci/run sets it once tests/slurm/cluster-up.sh has a cluster up)"
        );
        return;
    }
    let work = std::env::temp_dir().join(format!("grove-slurm-{}", std::process::id()));
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/slurm/array.sh");
    let o = std::process::Command::new("sh")
        .arg(script)
        .env("GROVE", env!("CARGO_BIN_EXE_grove"))
        .env("WORK", &work)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "tests/slurm/array.sh failed:\n{text}");
    assert!(text.contains("second array: 1 ran, 3 skipped"), "{text}");
    let _ = std::fs::remove_dir_all(&work);
}
