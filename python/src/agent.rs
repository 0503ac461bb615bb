//! A trained agent for Python: a run's checkpoint (our format) or the authors' published agent,
//! loaded by imagine-tools' loaders into the same [`BurnPolicy`] `playground evaluate` runs, and
//! its deterministic actions for (state, goal) as numpy.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Mutex;

use burn::prelude::Device;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use imagine_common::nets::encoder::EMBED_DIM;
use imagine_env::playground::{ACTION_DIM, STATE_DIM};
use imagine_tools::evaluation::{Policy, episode_scene};
use imagine_tools::import::{AuthorsAgent, BurnPolicy, load_checkpoint_dir};

use crate::{goal_tokens, scene_json};

create_exception!(
    _native,
    CheckpointError,
    PyValueError,
    "A checkpoint directory that cannot be loaded (missing file, wrong tensor shapes)."
);

/// A deterministic goal-conditioned policy (the actor and its goal encoder, inference only).
#[pyclass(module = "imagine_playground._native", frozen)]
struct Agent {
    policy: BurnPolicy,
    /// Goal embeddings already computed (the encoder runs once per goal).
    embeddings: Mutex<HashMap<String, Vec<f32>>>,
}

impl Agent {
    fn wrap(policy: BurnPolicy) -> Agent {
        Agent {
            policy,
            embeddings: Mutex::new(HashMap::new()),
        }
    }

    /// The goals' embeddings, row by row, computing the new ones in one batch.
    fn embeddings_of(&self, goals: &[String]) -> Vec<f32> {
        let mut cache = self.embeddings.lock().expect("no panic holds the cache");
        let mut new: Vec<&str> = goals
            .iter()
            .map(String::as_str)
            .filter(|g| !cache.contains_key(*g))
            .collect();
        new.sort_unstable();
        new.dedup();
        for (g, e) in new.iter().zip(self.policy.embed(&new)) {
            cache.insert(g.to_string(), e);
        }
        goals
            .iter()
            .flat_map(|g| cache[g].iter().copied())
            .collect()
    }
}

#[pymethods]
impl Agent {
    /// Our checkpoint directory: `actor.bpk` and `encoder.bpk` or `reward.bpk` (a run's
    /// checkpoint, or `playground convert-authors`'s output).
    #[staticmethod]
    fn load_checkpoint(dir: PathBuf) -> PyResult<Agent> {
        let policy = load_checkpoint_dir(&dir, &Device::flex())
            .map_err(|e| CheckpointError::new_err(e.to_string()))?;
        Ok(Agent::wrap(policy))
    }

    /// The authors' checkpoint directory (safetensors and reference.json).
    #[staticmethod]
    fn load_authors(dir: PathBuf) -> PyResult<Agent> {
        let device = Device::flex();
        let agent = AuthorsAgent::load(&dir, &device)
            .map_err(|e| CheckpointError::new_err(e.to_string()))?;
        Ok(Agent::wrap(agent.policy(&device)))
    }

    /// Deterministic actions (n×3 float32) for states (n×240 float32, [o_t, o_t − o_0]) and one
    /// goal per row.
    fn act<'py>(
        &self,
        py: Python<'py>,
        states: PyReadonlyArray2<'py, f32>,
        goals: Vec<String>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let shape = states.shape();
        if shape[1] != STATE_DIM {
            return Err(PyValueError::new_err(format!(
                "states: expected shape (n, {STATE_DIM}), got {shape:?}"
            )));
        }
        let n = shape[0];
        if goals.len() != n {
            return Err(PyValueError::new_err(format!(
                "goals: expected one goal per state ({n}), got {}",
                goals.len()
            )));
        }
        for g in &goals {
            goal_tokens(g)?;
        }
        let s: Vec<f32> = states.as_array().iter().copied().collect();
        let actions = py.detach(|| {
            let e = self.embeddings_of(&goals);
            self.policy.act(&s, &e, n)
        });
        PyArray1::from_vec(py, actions).reshape([n, ACTION_DIM])
    }

    /// The goal embeddings (n×100 float32) the policy gets.
    fn embed<'py>(
        &self,
        py: Python<'py>,
        goals: Vec<String>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        for g in &goals {
            goal_tokens(g)?;
        }
        let e = py.detach(|| self.embeddings_of(&goals));
        PyArray1::from_vec(py, e).reshape([goals.len(), EMBED_DIM])
    }
}

/// The scene of `playground evaluate`'s episode `rep` of `goal` with `seed` (the scenario
/// format's objects list as JSON text), as `record_episode` finds it.
#[pyfunction]
fn evaluation_scene(goal: &str, seed: u64, rep: usize) -> PyResult<String> {
    goal_tokens(goal)?;
    Ok(scene_json(&episode_scene(goal, seed, rep)))
}

/// Add the agent's class, error and functions to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CheckpointError", m.py().get_type::<CheckpointError>())?;
    m.add_class::<Agent>()?;
    m.add_function(wrap_pyfunction!(evaluation_scene, m)?)?;
    Ok(())
}
