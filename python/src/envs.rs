//! marvel's MuJoCo tasks (`env::MujocoEnv`, MuJoCo 2.2 through the FFI) for the gymnasium
//! classes of `marvel.env` and `marvel.vector`: one environment ([`NativeEnv`]), N of them
//! stepped together on Rust threads without the GIL ([`NativeVectorEnv`]), an OSMesa renderer
//! ([`EnvRenderer`]) and the bare physics loop the speed benchmark compares ([`physics_steps`]).
//!
//! Seeding follows marvel's rollouts: an environment reset with seed `s` draws its reset noise
//! from `rollout_rng(s, 0)`, the stream of rollout 0 of `marvel rollout --seed s`; a reset
//! without a seed continues the stream of the last seeded one.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use marvel::env::mujoco::load_task_model;
use marvel::env::{Env, EnvError, MujocoEnv, TaskInfo, TASKS};
use marvel::rollout::rollout_rng;
use marvel::sim::render::{RenderOptions, Renderer};
use marvel::sim::Model;

use crate::errors::{to_py, value_error};

/// The registry of tasks, one dict per task: marvel's name, the gym id it reproduces, its
/// dimensions, episode length, step length and control range.
#[pyfunction]
pub fn tasks<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    TASKS
        .iter()
        .map(|info| {
            let (_, model) = load_task_model(info.name, None).map_err(|e| to_py(e.into()))?;
            let d = PyDict::new(py);
            d.set_item("name", info.name)?;
            d.set_item("gym_id", info.gym_id)?;
            d.set_item("obs_dim", info.obs_dim)?;
            d.set_item("act_dim", info.act_dim)?;
            d.set_item("max_episode_steps", info.max_episode_steps)?;
            d.set_item("frame_skip", info.frame_skip)?;
            d.set_item("dt", model.timestep() * info.frame_skip as f64)?;
            d.set_item("ctrl_range", model.ctrl_range())?;
            Ok(d)
        })
        .collect()
}

/// Runs `steps` bare physics steps (`mj_step` with zero control from the model's reset state)
/// of `task`'s model and returns the seconds they took: MuJoCo's own speed, without marvel's
/// environment around it.
#[pyfunction]
pub fn physics_steps(py: Python<'_>, task: &str, steps: usize) -> PyResult<f64> {
    let (_, model) = load_task_model(task, None).map_err(|e| to_py(e.into()))?;
    py.allow_threads(move || {
        let mut data = marvel::sim::Data::new(model)?;
        data.reset()?;
        let start = Instant::now();
        for _ in 0..steps {
            data.step()?;
        }
        Ok(start.elapsed().as_secs_f64())
    })
    .map_err(|e: marvel::sim::SimError| to_py(e.into()))
}

/// One environment and the generator its reset noise comes from.
struct Slot {
    env: MujocoEnv,
    rng: ChaCha8Rng,
    /// The episode ended at the last step (vector env: the next step resets).
    done: bool,
}

impl Slot {
    fn new(info: &'static TaskInfo, model: Arc<Model>) -> Result<Slot, EnvError> {
        Ok(Slot {
            env: MujocoEnv::new(info, model)?,
            rng: ChaCha8Rng::from_entropy(),
            done: false,
        })
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), EnvError> {
        if let Some(seed) = seed {
            self.rng = rollout_rng(seed, 0);
        }
        self.env.reset(&mut self.rng)?;
        self.done = false;
        self.env.observation(obs);
        Ok(())
    }
}

/// What one step returned, besides the observation.
#[derive(Clone, Copy, Default)]
struct StepOut {
    reward: f64,
    terminated: bool,
    truncated: bool,
    diverged: bool,
}

fn task_of(task: &str, model: Option<PathBuf>) -> PyResult<(&'static TaskInfo, Arc<Model>)> {
    load_task_model(task, model.as_deref()).map_err(|e| to_py(e.into()))
}

/// One of marvel's MuJoCo tasks, for `marvel.env.MarvelEnv`.
#[pyclass(module = "marvel._native")]
pub struct NativeEnv {
    info: &'static TaskInfo,
    slot: Mutex<Slot>,
}

impl NativeEnv {
    fn slot(&self) -> MutexGuard<'_, Slot> {
        // A panic while stepping cannot leave a half-stepped slot visible: the panic becomes
        // a Python exception and the next reset starts over.
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl NativeEnv {
    /// The task `task` (marvel's name) on its built-in model, or on the MJCF file `model`.
    #[new]
    #[pyo3(signature = (task, model=None))]
    fn new(task: &str, model: Option<PathBuf>) -> PyResult<NativeEnv> {
        let (info, model) = task_of(task, model)?;
        let slot = Slot::new(info, model).map_err(|e| to_py(e.into()))?;
        Ok(NativeEnv {
            info,
            slot: Mutex::new(slot),
        })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.info.obs_dim
    }
    #[getter]
    fn act_dim(&self) -> usize {
        self.info.act_dim
    }
    #[getter]
    fn task(&self) -> &'static str {
        self.info.name
    }

    /// Starts an episode (its reset noise from `rollout_rng(seed, 0)`, or from the current
    /// stream without a seed) and returns the first observation.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut obs = vec![0.0; self.info.obs_dim];
        self.slot()
            .reset(seed, &mut obs)
            .map_err(|e| to_py(e.into()))?;
        Ok(obs.into_pyarray(py))
    }

    /// One environment step: (observation, reward, terminated, diverged). A diverged
    /// simulation (MuJoCo's warning, or a non-finite action) also counts as terminated.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool)> {
        let action = action.as_slice()?;
        let mut obs = vec![0.0; self.info.obs_dim];
        let mut slot = self.slot();
        let t = slot.env.step(action).map_err(|e| to_py(e.into()))?;
        slot.env.observation(&mut obs);
        Ok((
            obs.into_pyarray(py),
            t.reward,
            t.terminated || t.diverged,
            t.diverged,
        ))
    }

    /// An OSMesa renderer of this task's scene (the camera of `marvel render`).
    #[pyo3(signature = (width=480, height=480))]
    fn renderer(&self, width: usize, height: usize) -> PyResult<EnvRenderer> {
        let slot = self.slot();
        let options = RenderOptions {
            width,
            height,
            ..RenderOptions::default()
        };
        let renderer = Renderer::new(slot.env.data().model(), &options, &self.info.camera)
            .map_err(|e| to_py(e.into()))?;
        Ok(EnvRenderer { renderer })
    }

    /// The current state as an RGB image `[height, width, 3]` (uint8).
    fn render<'py>(
        &self,
        py: Python<'py>,
        renderer: &mut EnvRenderer,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let mut slot = self.slot();
        let r = &mut renderer.renderer;
        r.center_on_tracked_body(slot.env.data_mut())
            .map_err(|e| to_py(e.into()))?;
        let (w, h) = (r.width(), r.height());
        let rgb = r
            .render(slot.env.data_mut())
            .map_err(|e| to_py(e.into()))?
            .to_vec();
        PyArray1::from_vec(py, rgb).reshape([h, w, 3])
    }
}

/// MuJoCo's off-screen renderer (OSMesa); it stays on the thread that made it.
#[pyclass(module = "marvel._native", unsendable)]
pub struct EnvRenderer {
    renderer: Renderer,
}

/// `num_envs` environments of one task, stepped together on `threads` Rust threads without the
/// GIL, for `marvel.vector.MarvelVectorEnv`. An environment whose episode ended (terminated,
/// diverged or at the time limit) is reset by the next step, which ignores its action and
/// returns the reset observation with reward 0 (gymnasium's `AutoresetMode.NEXT_STEP`).
#[pyclass(module = "marvel._native")]
pub struct NativeVectorEnv {
    info: &'static TaskInfo,
    slots: Mutex<Vec<Slot>>,
    pool: Option<rayon::ThreadPool>,
    max_episode_steps: usize,
}

impl NativeVectorEnv {
    /// Runs `f` on each slot with its rows of the outputs, on the pool's threads.
    fn each<F>(&self, py: Python<'_>, obs: &mut [f64], out: &mut [StepOut], f: F) -> PyResult<()>
    where
        F: Fn(usize, &mut Slot, &mut [f64], &mut StepOut) -> Result<(), EnvError> + Sync + Send,
    {
        let od = self.info.obs_dim;
        let slots = &self.slots;
        let pool = self.pool.as_ref();
        py.allow_threads(move || {
            let mut slots = slots.lock().unwrap_or_else(|p| p.into_inner());
            let work = |(i, ((slot, o), r)): (usize, ((&mut Slot, &mut [f64]), &mut StepOut))| {
                f(i, slot, o, r)
            };
            let mut items = slots
                .iter_mut()
                .zip(obs.chunks_mut(od))
                .zip(out.iter_mut())
                .enumerate();
            match pool {
                None => items.try_for_each(work),
                Some(pool) => {
                    pool.install(|| items.collect::<Vec<_>>().into_par_iter().try_for_each(work))
                }
            }
        })
        .map_err(|e| to_py(e.into()))
    }
}

#[pymethods]
impl NativeVectorEnv {
    /// `num_envs` environments of `task`; `threads` worker threads (default: one per core, at
    /// most one per environment; 1 steps them on the calling thread). `max_episode_steps`
    /// (default: the task's) is the time limit that truncates an episode.
    #[new]
    #[pyo3(signature = (task, num_envs, threads=None, max_episode_steps=None, model=None))]
    fn new(
        task: &str,
        num_envs: usize,
        threads: Option<usize>,
        max_episode_steps: Option<usize>,
        model: Option<PathBuf>,
    ) -> PyResult<NativeVectorEnv> {
        if num_envs == 0 {
            return Err(value_error("num_envs must be at least 1"));
        }
        if threads == Some(0) {
            return Err(value_error("threads must be at least 1"));
        }
        if max_episode_steps == Some(0) {
            return Err(value_error("max_episode_steps must be at least 1"));
        }
        let (info, model) = task_of(task, model)?;
        let slots = (0..num_envs)
            .map(|_| Slot::new(info, model.clone()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| to_py(e.into()))?;
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = threads.unwrap_or(cores).min(num_envs);
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| value_error(format!("cannot start {threads} threads: {e}")))?,
            )
        } else {
            None
        };
        Ok(NativeVectorEnv {
            info,
            slots: Mutex::new(slots),
            pool,
            max_episode_steps: max_episode_steps.unwrap_or(info.max_episode_steps),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.lock().map_or(0, |s| s.len())
    }
    #[getter]
    fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// Resets every environment, environment `i` with `seeds[i]` (`None`: its current stream),
    /// and returns the observations `[num_envs, obs_dim]`.
    #[pyo3(signature = (seeds=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Option<Vec<Option<u64>>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.num_envs();
        let seeds = seeds.unwrap_or_else(|| vec![None; n]);
        if seeds.len() != n {
            return Err(value_error(format!(
                "seeds: expected {n} seeds (one per environment), found {}",
                seeds.len()
            )));
        }
        let mut obs = vec![0.0; n * self.info.obs_dim];
        let mut out = vec![StepOut::default(); n];
        self.each(py, &mut obs, &mut out, |i, slot, o, _| {
            slot.reset(seeds[i], o)
        })?;
        to_rows(py, obs, n, self.info.obs_dim)
    }

    /// Steps every environment with its row of `actions` `[num_envs, act_dim]`: returns
    /// observations, rewards, terminated, truncated and diverged, one row or entry per
    /// environment.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let n = self.num_envs();
        let (od, ad) = (self.info.obs_dim, self.info.act_dim);
        let shape = actions.shape();
        if shape != [n, ad] {
            return Err(value_error(format!(
                "actions: expected shape ({n}, {ad}), found {shape:?}"
            )));
        }
        let actions: Vec<f64> = actions.as_array().iter().copied().collect();
        let mut obs = vec![0.0; n * od];
        let mut out = vec![StepOut::default(); n];
        let limit = self.max_episode_steps;
        self.each(py, &mut obs, &mut out, |i, slot, o, r| {
            if slot.done {
                return slot.reset(None, o);
            }
            let t = slot.env.step(&actions[i * ad..(i + 1) * ad])?;
            slot.env.observation(o);
            *r = StepOut {
                reward: t.reward,
                terminated: t.terminated || t.diverged,
                truncated: slot.env.steps() >= limit,
                diverged: t.diverged,
            };
            slot.done = r.terminated || r.truncated;
            Ok(())
        })?;
        let col =
            |f: fn(&StepOut) -> bool| out.iter().map(f).collect::<Vec<bool>>().into_pyarray(py);
        Ok((
            to_rows(py, obs, n, od)?,
            out.iter()
                .map(|r| r.reward)
                .collect::<Vec<f64>>()
                .into_pyarray(py),
            col(|r| r.terminated),
            col(|r| r.truncated),
            col(|r| r.diverged),
        ))
    }
}

fn to_rows(
    py: Python<'_>,
    data: Vec<f64>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let array = Array2::from_shape_vec((rows, cols), data)
        .map_err(|e| value_error(format!("array shape: {e}")))?;
    Ok(array.into_pyarray(py))
}
