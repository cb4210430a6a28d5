//! The C and C++ programs, compiled with `-Wall -Wextra -Werror -pedantic` and run against the
//! freshly built libmmvae: every error path under ASan/UBSan (leaks included), the control-loop
//! example bit for bit against the Rust runtime, the C++ RAII wrapper, and the static library.

use std::path::{Path, PathBuf};
use std::process::Command;

use mmvae_runtime::{GenerateOptions, Model, ModelConfig, Session};

/// The small all-modality config the C tests use (shared with the allocation test).
const CONFIG: &str = include_str!("fixture_config.json");

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// target/<profile>, where cargo put libmmvae.so and libmmvae.a for this test run.
///
/// `cargo test` builds no cdylib or staticlib for integration tests, so the first caller builds
/// them with the same cargo and profile (the dependencies are already built: seconds).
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
            assert!(
                cargo.status().unwrap().success(),
                "building libmmvae failed"
            );
            dir
        })
        .clone()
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
    compile("gcc", "-std=c11", &sources, &exe, &[], static_lib);
    exe
}

fn run(exe: &Path, args: &[&str]) -> String {
    let out = Command::new(exe)
        .args(args)
        .env("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=1")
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
        "gcc",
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
        "g++",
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
    let bad = Command::new(&exe)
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

#[test]
fn shipped_model_through_the_c_abi_succeeds_in_simulation() {
    let dir = tempfile::tempdir().unwrap();
    let exe = control_loop(dir.path(), false);
    let model = format!("{ROOT}/models/reach-fixed.safetensors");
    let preset = mmvae_sim::presets::Preset::from_name("reach-fixed").unwrap();
    for i in 0..3 {
        let scene = mmvae_sim::test_scene(&preset, 31, i);
        let image = dir.path().join(format!("scene{i}.rgb"));
        std::fs::write(&image, mmvae_sim::render(&scene)).unwrap();
        let words = mmvae_sim::language::instruction(&scene).join(" ");
        let out = run(
            &exe,
            &[&model, image.to_str().unwrap(), &words, "--fast", "--bits"],
        );
        let verdict = mmvae_sim::replay::replay(&scene, &parse_bits(&out), 70);
        assert!(verdict.paper && verdict.code, "scene {i}: {verdict:?}");
    }
}
