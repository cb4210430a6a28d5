//! A tiny grid as a real Slurm array job: `tests/slurm/start.sh` brings up a single-node
//! cluster on this machine (installing Debian's slurm-wlm and munge when missing, as root),
//! `mmvae experiment --slurm` writes the batch script, `sbatch --wait` runs one cell per task,
//! and `--tables` gathers both cells.

mod common;

use std::process::Command;

fn mmvae(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mmvae"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_grid_runs_as_a_slurm_array_job_and_its_tables_gather_every_cell() {
    let start = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/slurm/start.sh");
    let up = Command::new("bash").arg(start).output().unwrap();
    assert!(
        up.status.success(),
        "no Slurm cluster: {}",
        String::from_utf8_lossy(&up.stderr)
    );

    let dir = tempfile::tempdir().unwrap();
    let grid = common::tiny_grid(dir.path(), "grid.toml", &["mvae", "mopoe"]);
    let g = grid.to_str().unwrap();
    let listed = mmvae(&["experiment", g, "--list"]);
    assert!(listed.status.success(), "{listed:?}");
    let listed = String::from_utf8_lossy(&listed.stdout).into_owned();
    assert_eq!(
        listed,
        "0 reach-fixed mvae sigma to do\n1 reach-fixed mopoe sigma to do\n"
    );

    let script = dir.path().join("grid.sbatch");
    let made = mmvae(&[
        "experiment",
        g,
        "--slurm",
        "-o",
        script.to_str().unwrap(),
        "--partition",
        "debug",
        "--cpus-per-task",
        "1",
        "--time",
        "00:20:00",
        "--concurrency",
        "2",
    ]);
    assert!(made.status.success(), "{made:?}");
    let text = std::fs::read_to_string(&script).unwrap();
    for line in [
        "#SBATCH --array=0-1%2",
        "#SBATCH --partition=debug",
        "#SBATCH --time=00:20:00",
        "--cell \"$SLURM_ARRAY_TASK_ID\"",
    ] {
        assert!(text.contains(line), "{line} not in\n{text}");
    }
    assert!(!text.contains("--gpus-per-task"), "{text}");

    let job = Command::new("sbatch")
        .args(["--wait", script.to_str().unwrap()])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let logs: String = std::fs::read_dir(dir.path().join("runs/slurm"))
        .map(|d| {
            d.flatten()
                .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
                .collect()
        })
        .unwrap_or_default();
    assert!(job.status.success(), "sbatch: {job:?}\ntask logs:\n{logs}");
    assert!(
        logs.contains("[cell 0]") && logs.contains("[cell 1]"),
        "{logs}"
    );

    let gathered = mmvae(&["experiment", g, "--tables"]);
    assert!(gathered.status.success(), "{gathered:?}");
    let tables = std::fs::read_to_string(dir.path().join("runs/tables.md")).unwrap();
    for m in ["mvae", "mopoe"] {
        assert!(
            tables.contains(&format!("| 1 fixed | {m} | **")),
            "no {m} row in\n{tables}"
        );
    }
    let listed = mmvae(&["experiment", g, "--list"]);
    assert_eq!(
        String::from_utf8_lossy(&listed.stdout),
        "0 reach-fixed mvae sigma done\n1 reach-fixed mopoe sigma done\n"
    );
}
