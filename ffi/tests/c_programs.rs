//! The C and C++ programs, compiled with `-Wall -Wextra -Werror -pedantic` and run against the
//! freshly built libmmvae: every error path under ASan/UBSan (leaks included), the control-loop
//! example bit for bit against the Rust runtime and through scene files to a verdict in the
//! simulator, the C++ RAII wrapper, the static library, the 1 kHz follower (no allocation in
//! its loop, a continuous path), and the inference calls under seccomp (no system call) and
//! under an allocator counter (no allocation).
//!
//! `cargo test --target T` builds them with T's compilers (`CC_<t>`, `CXX_<t>`) and runs them
//! through T's runner (`CARGO_TARGET_<T>_RUNNER`); .ci/cross-aarch64.sh does so under qemu.

use std::path::{Path, PathBuf};
use std::process::Command;

use mmvae_runtime::{GenerateOptions, Model, ModelConfig, Session};
use mmvae_sim::scene_files::{read_scene_file, read_trajectory_csv, write_scene_dir};

/// The small all-modality config the C tests use (shared with the allocation test).
const CONFIG: &str = include_str!("fixture_config.json");

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// The target these tests were compiled for (ffi/build.rs).
const TARGET: &str = env!("MMVAE_TARGET");

/// target/[<triple>/]<profile>, where cargo put libmmvae.so and libmmvae.a for this test run.
///
/// `cargo test` builds no cdylib or staticlib for integration tests, so the first caller builds
/// them with the same cargo, profile and target (the dependencies are already built: seconds).
fn lib_dir() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let exe = std::env::current_exe().unwrap();
            let dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
            let mut cargo = Command::new(env!("CARGO"));
            cargo.args(["build", "-p", "mmvae-ffi"]).current_dir(ROOT);
            if dir.ends_with("release") {
                cargo.arg("--release");
            }
            // Cargo puts a `--target` build's artifacts under target/<triple>/.
            if dir.parent().is_some_and(|d| d.ends_with(TARGET)) {
                cargo.args(["--target", TARGET]);
            }
            assert!(
                cargo.status().unwrap().success(),
                "building libmmvae failed"
            );
            dir
        })
        .clone()
}

/// The C and C++ compilers for `TARGET`: `CC_<target>` / `CXX_<target>` (the cc crate's
/// variables, the triple with `_` for `-`), else gcc and g++.
fn cc() -> String {
    compiler("CC", "gcc")
}
fn cxx() -> String {
    compiler("CXX", "g++")
}
fn compiler(var: &str, default: &str) -> String {
    std::env::var(format!("{var}_{}", TARGET.replace('-', "_"))).unwrap_or_else(|_| default.into())
}

/// The command that runs a program built for `TARGET`: cargo's `CARGO_TARGET_<TRIPLE>_RUNNER`
/// (e.g. `qemu-aarch64 -L /usr/aarch64-linux-gnu`) when it is set, the program itself otherwise.
fn runner() -> Option<Vec<String>> {
    let var = format!(
        "CARGO_TARGET_{}_RUNNER",
        TARGET.to_uppercase().replace('-', "_")
    );
    let words: Vec<String> = std::env::var(var)
        .ok()?
        .split_whitespace()
        .map(String::from)
        .collect();
    (!words.is_empty()).then_some(words)
}

/// Whether the runner is a qemu user-mode emulator, which refuses seccomp and ptrace (so no
/// seccomp sandbox and no LeakSanitizer) but traces system calls with `-strace`.
fn under_qemu() -> bool {
    runner().is_some_and(|r| {
        Path::new(&r[0])
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("qemu-"))
    })
}

/// `exe` as a command, through the runner when there is one (with `runner_options` after it).
fn program(exe: &Path, runner_options: &[&str]) -> Command {
    match runner() {
        Some(r) => {
            let mut cmd = Command::new(&r[0]);
            cmd.args(&r[1..]).args(runner_options).arg(exe);
            cmd
        }
        None => Command::new(exe),
    }
}

/// A model file with small seeded random weights.
fn write_fixture_model(path: &Path) {
    let cfg = ModelConfig::from_json(CONFIG).unwrap();
    std::fs::write(path, mmvae_runtime::synth::random_model_bytes(&cfg, 7)).unwrap();
}

/// Compile `sources` into `out`, linking libmmvae (shared unless `static_lib`).
fn compile(
    compiler: &str,
    std: &str,
    sources: &[&str],
    out: &Path,
    extra: &[&str],
    static_lib: bool,
) {
    let lib = lib_dir();
    let mut cmd = Command::new(compiler);
    cmd.args([std, "-Wall", "-Wextra", "-Werror", "-pedantic", "-g"])
        .arg(format!("-I{ROOT}/include"))
        .arg(format!("-I{ROOT}/examples/cpp"))
        .args(extra)
        .args(sources.iter().map(|s| format!("{ROOT}/{s}")))
        .arg("-o")
        .arg(out);
    if static_lib {
        cmd.arg(lib.join("libmmvae.a"))
            .args(["-lpthread", "-ldl", "-lm"]);
    } else {
        cmd.arg(format!("-L{}", lib.display()))
            .arg(format!("-Wl,-rpath,{}", lib.display()))
            .args(["-lmmvae", "-lm"]);
    }
    let status = cmd.status().expect("compiler runs");
    assert!(status.success(), "{compiler} failed on {sources:?}");
}

/// The control-loop example built into `dir`, linked against the shared or the static library.
fn control_loop(dir: &Path, static_lib: bool) -> PathBuf {
    let exe = dir.join(if static_lib {
        "control_loop_static"
    } else {
        "control_loop"
    });
    let sources = ["examples/c/control_loop.c"];
    compile(&cc(), "-std=c11", &sources, &exe, &[], static_lib);
    exe
}

fn run(exe: &Path, args: &[&str]) -> String {
    // LeakSanitizer stops the world through ptrace, which qemu-user does not emulate: leaks are
    // the native run's to find.
    let leaks = if under_qemu() { 0 } else { 1 };
    let out = program(exe, &[])
        .args(args)
        .env(
            "ASAN_OPTIONS",
            format!("detect_leaks={leaks}:abort_on_error=1"),
        )
        .env("UBSAN_OPTIONS", "halt_on_error=1:print_stacktrace=1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{} failed\nstdout:\n{stdout}\nstderr:\n{}",
        exe.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

struct Fixture {
    dir: tempfile::TempDir,
    model: PathBuf,
    image: PathBuf,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.safetensors");
    write_fixture_model(&model);
    let image = dir.path().join("scene.rgb");
    std::fs::write(
        &image,
        (0..16 * 16 * 3)
            .map(|i| (i * 37 % 251) as u8)
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    Fixture { dir, model, image }
}

#[test]
fn c_error_paths_pass_under_asan_and_ubsan() {
    let f = fixture();
    let bytes = std::fs::read(&f.model).unwrap();
    let truncated = f.dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let garbage = f.dir.path().join("garbage.safetensors");
    std::fs::write(
        &garbage,
        (0..4096u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    let exe = f.dir.path().join("api_errors");
    compile(
        &cc(),
        "-std=c11",
        &["ffi/tests/c/api_errors.c"],
        &exe,
        &["-fsanitize=address,undefined", "-fno-omit-frame-pointer"],
        false,
    );
    let out = run(
        &exe,
        &[
            f.model.to_str().unwrap(),
            truncated.to_str().unwrap(),
            garbage.to_str().unwrap(),
        ],
    );
    assert!(out.contains("all checks passed"), "{out}");
}

#[test]
fn c_control_loop_equals_rust_runtime_bit_for_bit() {
    let f = fixture();
    let exe = control_loop(f.dir.path(), false);
    let out = run(
        &exe,
        &[
            f.model.to_str().unwrap(),
            f.image.to_str().unwrap(),
            "move left the soap",
            "--fast",
            "--bits",
        ],
    );
    let c_bits: Vec<u32> = parse_bits(&out)
        .iter()
        .flatten()
        .map(|v| v.to_bits())
        .collect();

    let model = Model::from_safetensors(&std::fs::read(&f.model).unwrap()).unwrap();
    let mut session = Session::new(&model).unwrap();
    let mut tokens = [0u32; 8];
    let n = model.tokenize("move left the soap", &mut tokens).unwrap();
    let mut traj = vec![0f32; 10 * 4];
    let image = std::fs::read(&f.image).unwrap();
    let steps = session
        .generate(
            &model,
            &image,
            &tokens[..n],
            &mut traj,
            &GenerateOptions::default(),
        )
        .unwrap();
    let rust_bits: Vec<u32> = traj[..steps * 4].iter().map(|v| v.to_bits()).collect();
    assert_eq!(c_bits, rust_bits, "C output:\n{out}");
    assert!(out.contains("caption"), "{out}");
}

#[test]
fn cpp_raii_wrapper_example_runs() {
    let f = fixture();
    let exe = f.dir.path().join("generate_cpp");
    compile(
        &cxx(),
        "-std=c++17",
        &["examples/cpp/generate.cpp"],
        &exe,
        &[],
        false,
    );
    let out = run(
        &exe,
        &[f.model.to_str().unwrap(), "lift", f.image.to_str().unwrap()],
    );
    assert!(out.starts_with("10 steps"), "{out}");
    // A bad instruction surfaces as a C++ exception with the library's message.
    let bad = program(&exe, &[])
        .args([f.model.to_str().unwrap(), "lift the banana"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("banana"));
}

#[test]
fn static_library_links_and_runs() {
    let f = fixture();
    let exe = control_loop(f.dir.path(), true);
    let out = run(
        &exe,
        &[
            f.model.to_str().unwrap(),
            f.image.to_str().unwrap(),
            "reach",
            "--fast",
        ],
    );
    assert!(out.contains("generate"), "{out}");
}

/// Trajectory steps from the control loop's `--bits` output.
fn parse_bits(out: &str) -> Vec<[f32; 4]> {
    out.lines()
        .filter(|l| l.len() == 35 && l.split(' ').all(|w| w.len() == 8))
        .map(|l| {
            let v: Vec<f32> = l
                .split(' ')
                .map(|w| f32::from_bits(u32::from_str_radix(w, 16).unwrap()))
                .collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

/// The README's C loop, through files: `mmvae scene`'s folder -> the control loop's CSV ->
/// replay in the simulator (the library functions under `mmvae scene` and `mmvae replay`).
#[test]
fn scene_files_through_the_c_program_replay_to_success() {
    let dir = tempfile::tempdir().unwrap();
    let exe = control_loop(dir.path(), false);
    let model = format!("{ROOT}/models/reach-fixed.safetensors");
    let preset = mmvae_sim::presets::Preset::from_name("reach-fixed").unwrap();
    for i in 0..3 {
        let scene_dir = dir.path().join(format!("scene{i}"));
        write_scene_dir(&preset, 31, i, &scene_dir).unwrap();
        let instruction = std::fs::read_to_string(scene_dir.join("instruction.txt")).unwrap();
        let csv = scene_dir.join("traj.csv");
        run(
            &exe,
            &[
                &model,
                scene_dir.join("scene.ppm").to_str().unwrap(),
                instruction.trim(),
                "--fast",
                "--csv",
                csv.to_str().unwrap(),
            ],
        );
        let scene = read_scene_file(&scene_dir.join("scene.json")).unwrap();
        let trajectory = read_trajectory_csv(&csv).unwrap();
        assert_eq!(trajectory.len(), 100);
        let verdict = mmvae_sim::replay::replay(&scene.scene, &trajectory, 70);
        assert!(verdict.paper && verdict.code, "scene {i}: {verdict:?}");
    }
}

/// `ffi/tests/c/alloc_guard.c` built as an LD_PRELOAD shim watching the thread `thread`.
fn alloc_guard(dir: &Path, thread: &str) -> PathBuf {
    let so = dir.join("alloc_guard.so");
    let status = Command::new(cc())
        .args([
            "-std=c11", "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror",
        ])
        .arg(format!("-DALLOC_GUARD_THREAD=\"{thread}\""))
        .arg(format!("{ROOT}/ffi/tests/c/alloc_guard.c"))
        .arg("-o")
        .arg(&so)
        .status()
        .unwrap();
    assert!(status.success(), "building alloc_guard.so failed");
    so
}

/// The numbers of the shim's report: (allocator calls in the thread, its sleeps, all calls).
fn alloc_guard_report(stderr: &str) -> (u64, u64, u64) {
    let line = stderr
        .lines()
        .find(|l| l.starts_with("alloc-guard:"))
        .unwrap_or_else(|| panic!("no alloc-guard report in:\n{stderr}"));
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    (numbers[0], numbers[1], numbers[2])
}

/// Per-axis bounds of the commanded path at 1 kHz: the simulator's 4 cm per 40 ms control
/// step, so at most 1 mm a tick, and the follower's acceleration bound (20 m/s^2, 2e-5 m per
/// tick^2) on the second difference. The CSV's f32 rounding gets 1e-6 m.
fn assert_continuous(path: &[[f32; 4]]) {
    let axis =
        |a: &[f32; 4], b: &[f32; 4]| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0f32, f32::max);
    for w in path.windows(2) {
        assert!(axis(&w[0], &w[1]) <= 1e-3 + 1e-6, "{w:?}");
    }
    for w in path.windows(41) {
        assert!(
            axis(&w[0], &w[40]) <= 0.04 + 1e-6,
            "{:?} -> {:?}",
            w[0],
            w[40]
        );
    }
    for w in path.windows(3) {
        let second = (0..3)
            .map(|k| (w[2][k] - 2.0 * w[1][k] + w[0][k]).abs())
            .fold(0f32, f32::max);
        assert!(second <= 2e-5 + 2e-6, "{w:?}");
    }
}

#[test]
fn realtime_follow_commands_a_continuous_path_to_the_plans_end_without_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("realtime_follow");
    compile(
        &cxx(),
        "-std=c++17",
        &["examples/cpp/realtime_follow.cpp"],
        &exe,
        &["-O2", "-pthread"],
        false,
    );
    let guard = alloc_guard(dir.path(), "rt-follow");
    let preset = mmvae_sim::presets::Preset::from_name("reach-random").unwrap();
    let mut args = vec![format!("{ROOT}/models/reach-random.safetensors")];
    for i in 0..3 {
        let scene_dir = dir.path().join(format!("scene{i}"));
        write_scene_dir(&preset, 17, i, &scene_dir).unwrap();
        args.push(scene_dir.join("scene.ppm").to_str().unwrap().to_string());
        args.push("reach".into());
    }
    let (csv, log) = (
        dir.path().join("plan.csv"),
        dir.path().join("commanded.csv"),
    );
    args.extend(
        [
            "--every",
            "0.8",
            "--csv",
            csv.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let mut follow = if under_qemu() {
        // qemu-user's -E sets the guest's environment; LD_PRELOAD in its own would also reach
        // the (x86-64) emulator.
        program(&exe, &["-E", &format!("LD_PRELOAD={}", guard.display())])
    } else {
        let mut cmd = program(&exe, &[]);
        cmd.env("LD_PRELOAD", &guard);
        cmd
    };
    let out = follow.args(&args).output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(
        stdout.contains("3 plans") && stdout.contains("period p50"),
        "{stdout}"
    );
    let (in_loop, sleeps, everywhere) = alloc_guard_report(&stderr);
    assert_eq!(in_loop, 0, "the 1 kHz loop allocated: {stderr}");
    assert!(sleeps > 1500, "the loop ran {sleeps} ticks: {stderr}");
    assert!(
        everywhere > 0,
        "the shim saw no allocation at all: {stderr}"
    );

    // The commanded log: t_ms, then x, y, z, gripper; read as a 5-column CSV.
    let commanded: Vec<[f32; 4]> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f32> = l.split(',').skip(1).map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    assert!(commanded.len() > 1500, "{} ticks", commanded.len());
    assert_continuous(&commanded);
    let plan = read_trajectory_csv(&csv).unwrap();
    let (end, last) = (commanded.last().unwrap(), plan.last().unwrap());
    for k in 0..3 {
        assert!(
            (end[k] - last[k]).abs() < 1e-4,
            "ended at {end:?}, plan ends at {last:?}"
        );
    }
    assert_eq!(end[3], last[3]);
    // It followed the plan. A plan starts at the arm's home pose, where the arm is not when
    // the plan arrives mid-motion, so the follower blends into it at its velocity bound; from
    // the plan's second half on, every waypoint is passed within 1 cm.
    for w in &plan[plan.len() / 2..] {
        let nearest = commanded
            .iter()
            .map(|c| (0..3).map(|k| (c[k] - w[k]).powi(2)).sum::<f32>().sqrt())
            .fold(f32::INFINITY, f32::min);
        assert!(nearest < 0.01, "waypoint {w:?} missed by {nearest} m");
    }
}

/// The allocator calls a C program sees, on a shipped model (ffi/src/alloc_test.rs counts the
/// Rust allocator's on the test config; this counts glibc's, which libmmvae reaches through it).
#[test]
fn generate_caption_and_encode_call_no_allocator_function_from_c() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("no_allocs");
    compile(
        &cc(),
        "-std=c11",
        &["ffi/tests/c/no_allocs.c", "ffi/tests/c/alloc_guard.c"],
        &exe,
        &["-DALLOC_GUARD_THREAD=\"hot-path\""],
        false,
    );
    let model = format!("{ROOT}/models/tabletop.safetensors");
    let counted = |args: &[&str]| {
        let out = program(&exe, &[]).arg(&model).args(args).output().unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert!(out.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
        assert!(stdout.contains("no-allocs: 30 calls"), "{stdout}");
        let (inside, _, everywhere) = alloc_guard_report(&stderr);
        assert!(
            everywhere > 0,
            "the guard saw no allocation at all: {stderr}"
        );
        inside
    };
    assert_eq!(counted(&["move left the soap"]), 0);
    // The guard sees an allocation made there.
    assert_eq!(counted(&["move left the soap", "--alloc-inside"]), 2);
}

#[test]
fn generate_caption_and_encode_make_no_system_call() {
    let f = fixture();
    let exe = f.dir.path().join("no_syscalls");
    compile(
        &cc(),
        "-std=c11",
        &["ffi/tests/c/no_syscalls.c"],
        &exe,
        &[],
        false,
    );
    let model = f.model.to_str().unwrap();
    if under_qemu() {
        // qemu-user refuses seccomp; its -strace logs every system call the program makes.
        let traced = |args: &[&str]| {
            let out = program(&exe, &["-strace"]).args(args).output().unwrap();
            assert!(out.status.success(), "{out:?}");
            let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
            (
                stdout,
                syscalls_between_marks(&String::from_utf8_lossy(&out.stderr)),
            )
        };
        let (out, inside) = traced(&[model, "--traced"]);
        assert!(out.contains("no-syscalls: 300 calls"), "{out}");
        assert_eq!(
            inside,
            Vec::<String>::new(),
            "system calls in the marked section"
        );
        // The tracer sees them: loading a model inside the section opens and reads a file.
        let (_, inside) = traced(&[model, "--traced", "--load-after"]);
        assert!(inside.iter().any(|c| c.starts_with("openat")), "{inside:?}");
        return;
    }
    let out = run(&exe, &[model]);
    assert!(out.contains("no-syscalls: 300 calls"), "{out}");
    // The sandbox bites: loading a model (open, read, mmap) in strict mode is killed.
    let killed = program(&exe, &[])
        .args([model, "--load-after"])
        .output()
        .unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(killed.status.signal(), Some(9), "{killed:?}");
}

/// The system calls that `qemu-* -strace` logged between no_syscalls.c's two getppid marks
/// (lines `PID name(args) = result`).
fn syscalls_between_marks(strace: &str) -> Vec<String> {
    let calls: Vec<&str> = strace
        .lines()
        .filter_map(|l| l.split_once(' ').map(|(_, call)| call.trim_start()))
        .filter(|call| call.contains('('))
        .collect();
    let marks: Vec<usize> = (0..calls.len())
        .filter(|&i| calls[i].starts_with("getppid("))
        .collect();
    assert_eq!(marks.len(), 2, "expected two getppid marks in:\n{strace}");
    calls[marks[0] + 1..marks[1]]
        .iter()
        .map(|c| c.to_string())
        .collect()
}
