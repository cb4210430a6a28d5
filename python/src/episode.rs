//! `Episode`: test scene `index` of a seed's stream (the scenes `mmvae eval --seed` runs),
//! executed one 25 Hz control step at a time as the simulator's replay executes a trajectory,
//! and judged under both protocols at the end.

use mmvae_sim::camera::{render_raw, render_world, Camera};
use mmvae_sim::presets::Preset;
use mmvae_sim::replay::Execution;
use mmvae_sim::scene::Scene;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::world::{World, WorldOptions};
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{to_python, Error};

/// The 36 presets' names, in the benchmark's order.
#[pyfunction]
pub fn presets() -> Vec<&'static str> {
    Preset::names().collect()
}

fn rgb(py: Python<'_>, bytes: Vec<u8>, side: usize) -> Bound<'_, PyArray3<u8>> {
    Array3::from_shape_vec((side, side, 3), bytes)
        .expect("side x side RGB bytes")
        .into_pyarray(py)
}

/// One test scene being executed.
#[pyclass(module = "mmvae._native")]
pub struct Episode {
    preset: Preset,
    scene: Scene,
    settings: SimSettings,
    /// `None` once judged.
    execution: Option<Execution>,
    /// The camera image before the first step: the model's input, as `mmvae eval` renders it.
    start: Vec<u8>,
    steps: usize,
    /// Measured grasp point after the last step (the start pose before any) and the gripper
    /// as last commanded: 1 open (at the start too), -1 closed.
    state: [f32; 4],
}

impl Episode {
    fn running(&mut self) -> PyResult<&mut Execution> {
        self.execution
            .as_mut()
            .ok_or_else(|| Error::new_err("the episode has been judged; start a new one"))
    }
}

#[pymethods]
impl Episode {
    /// Test scene `index` of `seed` for `preset`, its world built for the `arm` drive
    /// ("motors" or "kinematic").
    #[new]
    #[pyo3(signature = (preset, seed, index, arm="motors"))]
    fn new(py: Python<'_>, preset: &str, seed: u64, index: usize, arm: &str) -> PyResult<Self> {
        let preset: Preset = preset.parse().map_err(|e| Error::new_err(format!("{e}")))?;
        let arm: ArmDrive = arm.parse().map_err(Error::new_err)?;
        let settings = SimSettings {
            arm,
            ..SimSettings::default()
        };
        let (scene, start, execution) = py.detach(|| {
            let scene = mmvae_sim::test_scene(&preset, seed, index);
            let start = mmvae_sim::render(&scene);
            let execution = Execution::new(&scene, &settings);
            (scene, start, execution)
        });
        let ee = execution.world.ee();
        Ok(Episode {
            preset,
            scene,
            settings,
            execution: Some(execution),
            start,
            steps: 0,
            state: [ee[0], ee[1], ee[2], 1.0],
        })
    }

    /// One control step toward `action` = (x, y, z, gripper): an absolute grasp-point target in
    /// metres (at most 4 cm per axis is taken) and a gripper command (> 0 opens, anything else
    /// closes). Returns the new `state`.
    fn step(&mut self, py: Python<'_>, action: [f32; 4]) -> PyResult<[f32; 4]> {
        let execution = self.running()?;
        let [x, y, z, _] = py.detach(|| execution.step(action));
        self.steps += 1;
        // The gripper as the world reads the command, in the datasets' values (1 open, -1 closed).
        let gripper = if action[3] > 0.0 { 1.0 } else { -1.0 };
        self.state = [x, y, z, gripper];
        Ok(self.state)
    }

    /// Idle where the task needs it (the drawer tasks), then judge under both protocols:
    /// `{paper, code, distances, grasp_assist}`. The episode takes no step after this.
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let execution = self
            .execution
            .take()
            .ok_or_else(|| Error::new_err("the episode has been judged already"))?;
        let verdict = py.detach(|| execution.finish());
        to_python(py, &verdict)
    }

    /// The `(64, 64, 3)` uint8 camera image now, as datasets store it: before the first step
    /// the image `mmvae eval` gives a model, after it the executing world.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let side = mmvae_sim::camera::IMAGE_SIZE;
        let bytes = match (&self.execution, self.steps) {
            (_, 0) => self.start.clone(),
            (Some(ex), _) => {
                py.detach(|| render_world(&ex.world, self.settings.render_size as usize))
            }
            (None, _) => {
                return Err(Error::new_err(
                    "the episode has been judged; start a new one",
                ))
            }
        };
        Ok(rgb(py, bytes, side))
    }

    /// A `(size, size, 3)` uint8 frame of the world now, rendered at that size.
    #[pyo3(signature = (size=128))]
    fn frame<'py>(&self, py: Python<'py>, size: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if !(16..=1024).contains(&size) {
            return Err(Error::new_err(format!(
                "size: {size} is outside 16..=1024 pixels"
            )));
        }
        let camera = Camera::default();
        let bytes = match (&self.execution, self.steps) {
            // The executing world's collision view is refreshed by its first step; refreshing
            // it sooner would change the contacts it starts from, so the start is a world of
            // its own (as `mmvae_sim::episode::film` does).
            (_, 0) => py.detach(|| {
                let mut still = World::new(&self.scene, &self.settings, &WorldOptions::default());
                still.update_queries();
                render_raw(&still, &camera, size).into_raw()
            }),
            (Some(ex), _) => py.detach(|| render_raw(&ex.world, &camera, size).into_raw()),
            (None, _) => {
                return Err(Error::new_err(
                    "the episode has been judged; start a new one",
                ))
            }
        };
        Ok(rgb(py, bytes, size))
    }

    /// The measured grasp point (m) and the gripper as last commanded (1 open, -1 closed).
    #[getter]
    fn state(&self) -> [f32; 4] {
        self.state
    }

    /// Control steps taken.
    #[getter]
    fn steps(&self) -> usize {
        self.steps
    }

    #[getter]
    fn preset(&self) -> &'static str {
        self.preset.name()
    }

    /// The instruction's words ("" for the drawer tasks, which have none).
    #[getter]
    fn instruction(&self) -> String {
        mmvae_sim::language::instruction(&self.scene).join(" ")
    }

    /// The instruction's token ids in the simulator's vocabulary (`VOCAB`).
    #[getter]
    fn tokens(&self) -> Vec<u32> {
        mmvae_sim::instruction_tokens(&self.scene)
    }

    /// The scene's facts: its seed, task, objects, target, drawer and robot base.
    #[getter]
    fn scene<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.scene)
    }

    /// The simulator settings the episode runs under.
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        Ok(to_python(py, &self.settings)?.cast_into::<PyDict>()?)
    }
}
