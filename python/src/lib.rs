//! `imagine_playground._native`: the Playground of `imagine-env` for Python. The gymnasium
//! classes (`imagine_playground/`) are thin Python over [`Worlds`]: N worlds stepped here with
//! the interpreter released, their states written straight into new numpy arrays. Also the goal
//! sets, the goal encoding, CGH imagination, the scenario replay and, with the `agent` feature,
//! a trained agent ([`agent::Agent`]).

use numpy::{
    PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};

use imagine_env::grammar::{MAX_TOKENS, Split, VOCAB_SIZE, catalog, encode_goal, vocabulary};
use imagine_env::imagination::{self, ImaginationConfig, ImaginationMethod};
use imagine_env::playground::{
    ACTION_DIM, ARENA, EPISODE_STEPS, N_MOVING, N_OBJECTS, OBS_DIM, Object, Playground, STATE_DIM,
};
use imagine_env::reference_data;
use imagine_env::rng::Rng;
use imagine_env::scenario::Scenario;
use imagine_env::social_partner::{Descriptions, GoalJudge, describe, organise_scene};

#[cfg(feature = "agent")]
mod agent;

create_exception!(
    _native,
    GoalError,
    PyValueError,
    "A goal with a word outside the grammar's vocabulary, more than 4 words or none, or an unknown goal set."
);
create_exception!(
    _native,
    ActionError,
    PyValueError,
    "An action of the wrong shape or dtype, or with a value that is not finite."
);
create_exception!(
    _native,
    EpisodeOverError,
    PyRuntimeError,
    "step() after the episode's 50 steps (or before the first reset()): call reset()."
);
create_exception!(
    _native,
    SceneError,
    PyValueError,
    "A scene given to reset() that is not three valid objects."
);

/// A new numpy array, one row per world.
type Rows<'py, T> = Bound<'py, PyArray2<T>>;
/// A new numpy vector (one entry per world, or one world's row).
type Column<'py, T> = Bound<'py, PyArray1<T>>;

/// What `Worlds.step` returns, gymnasium's `VectorEnv.step` tuple: observations
/// (`{"observation": n×240 float32, "goal": n×4 int64}`), rewards, terminated, truncated, info.
type Stepped<'py> = (
    Bound<'py, PyDict>,
    Column<'py, f64>,
    Column<'py, bool>,
    Column<'py, bool>,
    Bound<'py, PyDict>,
);

/// The stream the env draws goals from, apart from the scene stream, so that a seeded reset with
/// a given goal organises the scene exactly as an actor's seeded episode does
/// (`EpisodeSpec::seeded`: the scene from `Rng::new(seed)`).
const GOAL_STREAM: u64 = 0x60a1_5eed;

/// The token ids of a goal (vocabulary indices, 0-padded to 4), or the [`GoalError`] that names
/// the offending word.
fn goal_tokens(goal: &str) -> PyResult<[i64; MAX_TOKENS]> {
    let words: Vec<&str> = goal.split_whitespace().collect();
    if words.is_empty() {
        return Err(GoalError::new_err("goal '': a goal has 1 to 4 words"));
    }
    encode_goal(goal).map_err(|e| GoalError::new_err(format!("goal {goal:?}: {e}")))?;
    let mut t = [0i64; MAX_TOKENS];
    for (k, w) in words.iter().enumerate() {
        t[k] = imagine_env::grammar::word_index(w).expect("encode_goal checked every word") as i64;
    }
    Ok(t)
}

/// The goals of a split (`train`, `test`, `extra`), optionally only the test goals of one
/// generalisation type (1–5), in catalog (sorted) order.
fn goals_of(split: &str, generalisation_type: Option<u8>) -> PyResult<Vec<String>> {
    let c = catalog();
    let split = match split {
        "train" => Split::Train,
        "test" => Split::Test,
        "extra" => Split::Extra,
        other => {
            return Err(GoalError::new_err(format!(
                "goal set {other:?}: expected \"train\", \"test\" or \"extra\""
            )));
        }
    };
    if let Some(t) = generalisation_type
        && (split != Split::Test || !(1..=5).contains(&t))
    {
        return Err(GoalError::new_err(format!(
            "generalisation type {t}: only the test set has types, 1 to 5"
        )));
    }
    Ok(c.ids(split)
        .filter(|&id| generalisation_type.is_none() || c.test_type(id) == generalisation_type)
        .map(|id| c.text(id).to_string())
        .collect())
}

/// A scene from the scenario format's `objects` list (JSON text), checked like a scenario file
/// and describable by the social partner.
fn parse_scene(json: &str) -> PyResult<[Object; N_OBJECTS]> {
    let objects: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| SceneError::new_err(format!("scene: malformed JSON: {e}")))?;
    let v = serde_json::json!({"objects": objects, "actions": []});
    let s =
        Scenario::from_value(&v, None).map_err(|e| SceneError::new_err(format!("scene: {e}")))?;
    let pg = Playground::new(s.objects);
    describe(pg.initial_observation(), pg.initial_observation())
        .map_err(|e| SceneError::new_err(format!("scene: {e}")))?;
    Ok(s.objects)
}

/// A scene as the scenario format's `objects` list (JSON text).
fn scene_json(objects: &[Object; N_OBJECTS]) -> String {
    let v: Vec<serde_json::Value> = objects
        .iter()
        .map(|o| {
            serde_json::json!({
                "type": o.ty.name(), "color": o.colour.name(), "rgb": o.rgb,
                "size": o.size, "position": o.pos,
            })
        })
        .collect();
    serde_json::Value::Array(v).to_string()
}

fn descriptions_dict<'py>(py: Python<'py>, d: &Descriptions) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    for split in [Split::Train, Split::Test, Split::Extra] {
        out.set_item(split.name(), d.sorted_strings(split))?;
    }
    Ok(out)
}

/// One world of [`Worlds`] and its episode.
struct World {
    /// `None` until the first reset.
    pg: Option<Playground>,
    goal: String,
    tokens: [i64; MAX_TOKENS],
    /// s_t as float32, written whole at reset and then only where a step changes o_t.
    state: [f32; STATE_DIM],
    /// Whether the goal holds, worked out for this episode's scene at reset.
    judge: Option<GoalJudge>,
    scene_rng: Rng,
    goal_rng: Rng,
}

impl World {
    fn new() -> World {
        World {
            pg: None,
            goal: String::new(),
            tokens: [0; MAX_TOKENS],
            state: [0.0; STATE_DIM],
            judge: None,
            scene_rng: Rng::new(0),
            goal_rng: Rng::derive(0, GOAL_STREAM),
        }
    }

    fn over(&self) -> bool {
        self.pg.as_ref().is_some_and(|p| p.steps() >= EPISODE_STEPS)
    }

    /// Start an episode. `goal` is already checked; `None` draws one from `goals`.
    fn reset(
        &mut self,
        goals: &[String],
        seed: Option<u64>,
        goal: Option<String>,
        scene: Option<[Object; N_OBJECTS]>,
    ) {
        if let Some(s) = seed {
            self.scene_rng = Rng::new(s);
            self.goal_rng = Rng::derive(s, GOAL_STREAM);
        }
        match goal {
            Some(g) => self.goal = g,
            None => self.goal.clone_from(self.goal_rng.choose(goals)),
        }
        self.tokens = goal_tokens(&self.goal).expect("goals are checked before a reset");
        let objects = scene.unwrap_or_else(|| organise_scene(&self.goal, &mut self.scene_rng));
        let pg = match &mut self.pg {
            Some(pg) => {
                pg.reset(objects);
                pg
            }
            None => self.pg.insert(Playground::new(objects)),
        };
        let o0 = pg.initial_observation();
        imagine_env::state::write(o0, o0, &mut self.state, |x| x as f32);
        self.judge =
            Some(GoalJudge::new(&self.goal, o0).expect("scenes are checked describable at reset"));
    }

    fn pg(&self) -> &Playground {
        self.pg.as_ref().expect("worlds are reset before use")
    }

    /// The social partner's descriptions of the scene now, against the episode's first
    /// observation.
    fn descriptions(&self) -> Descriptions {
        let pg = self.pg();
        describe(pg.initial_observation(), &pg.observation())
            .expect("scenes are checked describable at reset")
    }

    /// One step of the world, and of its state.
    fn step(&mut self, action: [f64; ACTION_DIM]) {
        let pg = self.pg.as_mut().expect("worlds are reset before use");
        pg.step(action);
        let mut moving = [0.0; N_MOVING];
        pg.observe_moving(&mut moving);
        imagine_env::state::update_moving(
            &moving,
            pg.initial_observation(),
            &mut self.state,
            |x| x as f32,
        );
    }

    /// Write s_t = [o_t, o_t − o_0] (f32) and the goal tokens; with `judge`, return whether the
    /// goal holds now (the social partner's rule, `oracle_success`).
    fn write(&self, state: &mut [f32], tokens: &mut [i64], judge: bool) -> bool {
        state.copy_from_slice(&self.state);
        tokens.copy_from_slice(&self.tokens);
        let pg = self.pg();
        judge
            && self
                .judge
                .expect("set at reset")
                .holds(pg.agent(), pg.objects())
    }
}

/// What one step of every world writes (one row per world).
struct StepOut<'a> {
    states: &'a mut [f32],
    tokens: &'a mut [i64],
    rewards: &'a mut [f64],
    truncated: &'a mut [bool],
    autoreset: &'a mut [bool],
}

/// N Playground worlds stepped together: the native side of `PlaygroundEnv` (N = 1, no
/// autoreset) and `PlaygroundVectorEnv` (next-step autoreset).
#[pyclass(module = "imagine_playground._native")]
struct Worlds {
    worlds: Vec<World>,
    /// The goal set a reset without a goal draws from.
    goals: Vec<String>,
    autoreset: bool,
    /// Judge the goal after every step (`reward="step"`), or only after the last one
    /// (`reward="final"`: the steps before get 0).
    every_step: bool,
}

impl Worlds {
    fn world(&self, i: usize) -> PyResult<&World> {
        let w = self.worlds.get(i).ok_or_else(|| {
            PyIndexError::new_err(format!("world {i}: there are {}", self.worlds.len()))
        })?;
        if w.pg.is_none() {
            return Err(EpisodeOverError::new_err(format!(
                "world {i}: call reset() first"
            )));
        }
        Ok(w)
    }

    fn check_steppable(&self) -> PyResult<()> {
        for (i, w) in self.worlds.iter().enumerate() {
            if w.pg.is_none() {
                return Err(EpisodeOverError::new_err(
                    "step() before reset(): call reset() first",
                ));
            }
            if !self.autoreset && w.over() {
                let which = if self.worlds.len() == 1 {
                    String::new()
                } else {
                    format!("world {i}: ")
                };
                return Err(EpisodeOverError::new_err(format!(
                    "{which}step() after the episode ended ({EPISODE_STEPS} steps, truncated): call reset()"
                )));
            }
        }
        Ok(())
    }

    /// Step every world with its action (or, when its episode ended last step and autoreset is
    /// on, start its next episode and ignore the action).
    fn advance(&mut self, actions: &[f64], out: StepOut<'_>) {
        let goals = &self.goals;
        for (k, w) in self.worlds.iter_mut().enumerate() {
            let reset = w.over();
            if reset {
                w.reset(goals, None, None, None);
            } else {
                let a = &actions[k * ACTION_DIM..(k + 1) * ACTION_DIM];
                w.step([a[0], a[1], a[2]]);
            }
            let judge = !reset && (self.every_step || w.over());
            let hit = w.write(
                &mut out.states[k * STATE_DIM..(k + 1) * STATE_DIM],
                &mut out.tokens[k * MAX_TOKENS..(k + 1) * MAX_TOKENS],
                judge,
            );
            out.rewards[k] = if hit { 1.0 } else { 0.0 };
            out.truncated[k] = w.over();
            out.autoreset[k] = reset;
        }
    }
}

fn every_step(reward: &str) -> PyResult<bool> {
    match reward {
        "step" => Ok(true),
        "final" => Ok(false),
        other => Err(PyValueError::new_err(format!(
            "reward {other:?}: expected \"step\" (after every step) or \"final\" (after the last)"
        ))),
    }
}

/// A shape as Python writes it: `(3,)`, `(4, 3)`.
fn py_shape(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// An array's values in order, through `f`.
fn values_of<T: numpy::Element + Copy>(
    a: &Bound<'_, PyArrayDyn<T>>,
    f: impl Fn(T) -> f64,
) -> Vec<f64> {
    // SAFETY: read at once with the interpreter held (no Python code runs meanwhile) and no Rust
    // borrow of the caller's array exists; numpy's borrow tracking costs more than the copy.
    match unsafe { a.as_slice() } {
        Ok(v) => v.iter().map(|&x| f(x)).collect(),
        Err(_) => a.to_owned_array().iter().map(|&x| f(x)).collect(),
    }
}

/// The actions of one step as f64, checked: a float32 or float64 numpy array of `shape`, every
/// value finite.
fn read_actions(actions: &Bound<'_, PyAny>, shape: &[usize]) -> PyResult<Vec<f64>> {
    let Ok(arr) = actions.cast::<PyUntypedArray>() else {
        return Err(ActionError::new_err(format!(
            "action: expected a numpy array of shape {} and dtype float32, got {}",
            py_shape(shape),
            actions.get_type().name()?
        )));
    };
    if arr.shape() != shape {
        return Err(ActionError::new_err(format!(
            "action: expected shape {}, got {}",
            py_shape(shape),
            py_shape(arr.shape())
        )));
    }
    let values: Vec<f64> = if let Ok(a) = actions.cast::<PyArrayDyn<f32>>() {
        values_of(a, |x| x as f64)
    } else if let Ok(a) = actions.cast::<PyArrayDyn<f64>>() {
        values_of(a, |x| x)
    } else {
        return Err(ActionError::new_err(format!(
            "action: expected dtype float32 (or float64), got {}",
            arr.dtype().str()?
        )));
    };
    if let Some(k) = values.iter().position(|x| !x.is_finite()) {
        let at = if shape.len() == 1 {
            format!("action[{k}]")
        } else {
            format!("actions[{}, {}]", k / ACTION_DIM, k % ACTION_DIM)
        };
        return Err(ActionError::new_err(format!(
            "{at} is {}: actions must be finite",
            values[k]
        )));
    }
    Ok(values)
}

#[pymethods]
impl Worlds {
    /// `n` worlds; resets without a goal draw from `goals`; `autoreset`: next-step autoreset;
    /// `reward`: `"step"` (whether the goal holds after every step) or `"final"` (after the last).
    #[new]
    #[pyo3(signature = (n, goals, autoreset, reward="step"))]
    fn new(n: usize, goals: Vec<String>, autoreset: bool, reward: &str) -> PyResult<Worlds> {
        let every_step = every_step(reward)?;
        if n == 0 {
            return Err(PyValueError::new_err("num_envs: at least 1 world"));
        }
        if goals.is_empty() {
            return Err(GoalError::new_err("goals: the goal set is empty"));
        }
        for g in &goals {
            goal_tokens(g)?;
        }
        Ok(Worlds {
            worlds: (0..n).map(|_| World::new()).collect(),
            goals,
            autoreset,
            every_step,
        })
    }

    /// Number of worlds.
    fn __len__(&self) -> usize {
        self.worlds.len()
    }

    /// Start world `i`'s next episode: `seed` restarts its streams, `goal` (checked) or one drawn
    /// from the goal set, `scene` (the scenario format's objects as JSON text) or the social
    /// partner's organisation for the goal. Returns the goal.
    #[pyo3(signature = (i, seed=None, goal=None, scene=None))]
    fn reset(
        &mut self,
        i: usize,
        seed: Option<u64>,
        goal: Option<String>,
        scene: Option<&str>,
    ) -> PyResult<String> {
        if i >= self.worlds.len() {
            return Err(PyIndexError::new_err(format!(
                "world {i}: there are {}",
                self.worlds.len()
            )));
        }
        if let Some(g) = &goal {
            goal_tokens(g)?;
        }
        let scene = scene.map(parse_scene).transpose()?;
        let w = &mut self.worlds[i];
        w.reset(&self.goals, seed, goal, scene);
        Ok(w.goal.clone())
    }

    /// The states (n×240 float32) and goal tokens (n×4 int64) now.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<(Rows<'py, f32>, Rows<'py, i64>)> {
        for i in 0..self.worlds.len() {
            self.world(i)?;
        }
        let n = self.worlds.len();
        let states = PyArray2::<f32>::zeros(py, [n, STATE_DIM], false);
        let tokens = PyArray2::<i64>::zeros(py, [n, MAX_TOKENS], false);
        {
            // SAFETY: both arrays were created above (contiguous) and reach Python only after this
            // block; no other slice of them is alive (numpy's borrow tracking costs more than
            // the copy).
            let (s, t) = unsafe { (states.as_slice_mut()?, tokens.as_slice_mut()?) };
            for (k, w) in self.worlds.iter().enumerate() {
                w.write(
                    &mut s[k * STATE_DIM..(k + 1) * STATE_DIM],
                    &mut t[k * MAX_TOKENS..(k + 1) * MAX_TOKENS],
                    false,
                );
            }
        }
        Ok((states, tokens))
    }

    /// One step of every world: `actions` n×3 (float32 or float64, finite). Returns what
    /// gymnasium's `VectorEnv.step` does. `info` has, for the worlds whose episode ended,
    /// `descriptions` (per split an object array of sorted lists, None elsewhere) and `is_success`,
    /// and for those that started their next one instead of stepping, `goal`; each with its
    /// `_key` mask, the layout `SyncVectorEnv` gives. Built here rather than in Python, where
    /// building its object arrays was a sizeable share of a 64-world step.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Stepped<'py>> {
        let n = self.worlds.len();
        let a = read_actions(actions, &[n, ACTION_DIM])?;
        self.check_steppable()?;
        // SAFETY: uninitialised, but `advance` writes every entry of every row before they reach
        // Python (zeroing them first was a measurable share of a 64-world step).
        let (states, tokens, rewards, truncated) = unsafe {
            (
                PyArray2::<f32>::new(py, [n, STATE_DIM], false),
                PyArray2::<i64>::new(py, [n, MAX_TOKENS], false),
                PyArray1::<f64>::new(py, [n], false),
                PyArray1::<bool>::new(py, [n], false),
            )
        };
        let mut ended = vec![false; n];
        let mut started = vec![false; n];
        let mut hit = vec![0.0; n];
        // SAFETY: the arrays were created above and reach Python only at the end; these slices
        // end with `advance`.
        let out = unsafe {
            StepOut {
                states: states.as_slice_mut()?,
                tokens: tokens.as_slice_mut()?,
                rewards: rewards.as_slice_mut()?,
                truncated: truncated.as_slice_mut()?,
                autoreset: &mut started,
            }
        };
        py.detach(|| self.advance(&a, out));
        // SAFETY: as above; no other slice of these arrays is alive now.
        unsafe {
            ended.copy_from_slice(truncated.as_slice()?);
            hit.copy_from_slice(rewards.as_slice()?);
        }
        let obs = PyDict::new(py);
        obs.set_item("observation", states)?;
        obs.set_item("goal", tokens)?;
        let info = PyDict::new(py);
        if ended.contains(&true) {
            let splits = [Split::Train, Split::Test, Split::Extra];
            let mut lists: [Vec<Py<PyAny>>; 3] = std::array::from_fn(|_| Vec::with_capacity(n));
            for (k, &e) in ended.iter().enumerate() {
                let d = e.then(|| self.worlds[k].descriptions());
                for (list, split) in lists.iter_mut().zip(splits) {
                    list.push(match &d {
                        Some(d) => PyList::new(py, d.sorted_strings(split))?
                            .into_any()
                            .unbind(),
                        None => py.None(),
                    });
                }
            }
            let descriptions = PyDict::new(py);
            for (list, split) in lists.into_iter().zip(splits) {
                descriptions.set_item(split.name(), PyArray1::from_vec(py, list))?;
                descriptions.set_item(format!("_{}", split.name()), &truncated)?;
            }
            let success: Vec<bool> = ended
                .iter()
                .zip(&hit)
                .map(|(&e, &r)| e && r == 1.0)
                .collect();
            info.set_item("descriptions", descriptions)?;
            info.set_item("_descriptions", &truncated)?;
            info.set_item("is_success", PyArray1::from_vec(py, success))?;
            info.set_item("_is_success", &truncated)?;
        }
        if started.contains(&true) {
            let goals: Vec<Py<PyAny>> = (0..n)
                .map(|k| match started[k] {
                    true => PyString::new(py, &self.worlds[k].goal).into_any().unbind(),
                    false => py.None(),
                })
                .collect();
            info.set_item("goal", PyArray1::from_vec(py, goals))?;
            info.set_item("_goal", PyArray1::from_vec(py, started))?;
        }
        let terminated = PyArray1::<bool>::zeros(py, [n], false);
        Ok((obs, rewards, terminated, truncated, info))
    }

    /// One step of the single world: `action` of shape (3,). Returns the state (240 float32),
    /// the tokens (4 int64), the reward and whether the episode ended (truncated at 50 steps).
    fn step_one<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Column<'py, f32>, Column<'py, i64>, f64, bool)> {
        if self.worlds.len() != 1 {
            return Err(PyValueError::new_err("step_one: only for a single world"));
        }
        let a = read_actions(action, &[ACTION_DIM])?;
        self.check_steppable()?;
        let state = PyArray1::<f32>::zeros(py, [STATE_DIM], false);
        let tokens = PyArray1::<i64>::zeros(py, [MAX_TOKENS], false);
        let (mut reward, mut truncated, mut autoreset) = ([0.0], [false], [false]);
        // SAFETY: both arrays were created above and are returned only after `advance`.
        let (s, t) = unsafe { (state.as_slice_mut()?, tokens.as_slice_mut()?) };
        self.advance(
            &a,
            StepOut {
                states: s,
                tokens: t,
                rewards: &mut reward,
                truncated: &mut truncated,
                autoreset: &mut autoreset,
            },
        );
        Ok((state, tokens, reward[0], truncated[0]))
    }

    /// World `i`'s goal.
    fn goal(&self, i: usize) -> PyResult<String> {
        Ok(self.world(i)?.goal.clone())
    }

    /// Steps world `i` has taken in its episode.
    fn steps(&self, i: usize) -> PyResult<usize> {
        Ok(self.world(i)?.pg().steps())
    }

    /// The social partner's descriptions of world `i`'s scene now against its first
    /// observation (sorted, unique): `{"train": [...], "test": [...], "extra": [...]}`.
    fn descriptions<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        descriptions_dict(py, &self.world(i)?.descriptions())
    }

    /// World `i`'s observation o_t in the world's float64 (120 values).
    fn world_observation(&self, i: usize) -> PyResult<Vec<f64>> {
        Ok(self.world(i)?.pg().observation().to_vec())
    }

    /// World `i`'s scene now, in the scenario format's objects list (JSON text).
    fn scene(&self, i: usize) -> PyResult<String> {
        Ok(scene_json(self.world(i)?.pg().objects()))
    }
}

/// The goals of a split (`"train"`, `"test"`, `"extra"`), or of one generalisation type (1–5) of
/// the test set, sorted.
#[pyfunction]
#[pyo3(signature = (split, generalisation_type=None))]
fn goal_set(split: &str, generalisation_type: Option<u8>) -> PyResult<Vec<String>> {
    goals_of(split, generalisation_type)
}

/// `"train"`, `"test"` or `"extra"`, and for a test goal its generalisation type (1–5); a
/// sentence that is not a description gives `(None, None)`.
#[pyfunction]
fn goal_split(goal: &str) -> (Option<&'static str>, Option<u8>) {
    let c = catalog();
    match c.id(goal) {
        Some(id) => (Some(c.split(id).name()), c.test_type(id)),
        None => (None, None),
    }
}

/// The token ids (vocabulary indices, 0-padded to 4) of a goal; [`GoalError`] names a word
/// outside the vocabulary.
#[pyfunction]
fn encode_tokens(goal: &str) -> PyResult<Vec<i64>> {
    Ok(goal_tokens(goal)?.to_vec())
}

/// The goal sentence of token ids (the inverse of [`encode_tokens`]).
#[pyfunction]
fn decode_tokens(tokens: Vec<i64>) -> PyResult<String> {
    let v = vocabulary();
    let words: PyResult<Vec<&str>> = tokens
        .iter()
        .filter(|&&t| t != 0)
        .map(|&t| {
            v.get(t as usize).map(String::as_str).ok_or_else(|| {
                GoalError::new_err(format!("token {t}: the vocabulary has {VOCAB_SIZE} words"))
            })
        })
        .collect();
    // Goal words are lower-case in the vocabulary; the grammar capitalises the predicate.
    let mut s = words?.join(" ");
    if let Some(first) = s.get(0..1) {
        s = first.to_uppercase() + &s[1..];
    }
    Ok(s)
}

fn method_named(name: &str) -> PyResult<ImaginationMethod> {
    ImaginationMethod::ALL
        .into_iter()
        .find(|m| m.name() == name)
        .ok_or_else(|| {
            let names: Vec<&str> = ImaginationMethod::ALL.iter().map(|m| m.name()).collect();
            PyValueError::new_err(format!(
                "imagination method {name:?}: expected one of {}",
                names.join(", ")
            ))
        })
}

/// Goal imagination (the construction-grammar heuristic and its variants): feed known goals,
/// get the cumulative imagined list.
#[pyclass(module = "imagine_playground._native")]
struct GoalGenerator {
    inner: imagination::GoalGenerator,
}

#[pymethods]
impl GoalGenerator {
    /// A generator with order seed `seed` and filter `method` (`"cgh"`, `"low_coverage"`, …).
    #[new]
    #[pyo3(signature = (seed=0, method="cgh"))]
    fn new(seed: u64, method: &str) -> PyResult<GoalGenerator> {
        let config = ImaginationConfig {
            variant: method_named(method)?,
            ..ImaginationConfig::default()
        };
        Ok(GoalGenerator {
            inner: imagination::GoalGenerator::new(config, seed),
        })
    }

    /// Feed known goals and return everything imagined so far (generation order).
    fn imagine(&mut self, py: Python<'_>, known: Vec<String>) -> Vec<String> {
        py.detach(|| self.inner.imagine(&known))
    }

    /// Every sentence fed so far.
    fn known(&self) -> Vec<String> {
        self.inner.known().iter().cloned().collect()
    }
}

/// Coverage (imagined test goals / 64) and precision (achievable / imagined) of imagined goals.
#[pyfunction]
fn coverage_precision(imagined: Vec<String>) -> (f64, f64) {
    imagination::coverage_precision(&imagined)
}

/// Replay a scenario (the reference file's JSON: objects and actions) in the Rust world: its
/// actions as read (float64), its observations o_0 … o_T (float64) and the final descriptions.
#[pyfunction]
fn replay_scenario<'py>(py: Python<'py>, json: &str) -> PyResult<Bound<'py, PyDict>> {
    let s = Scenario::parse(json, None).map_err(|e| SceneError::new_err(e.to_string()))?;
    let r = s.replay().map_err(|e| SceneError::new_err(e.to_string()))?;
    let out = PyDict::new(py);
    let obs: Vec<Vec<f64>> = r.observations.iter().map(|o| o.to_vec()).collect();
    out.set_item("observations", obs)?;
    out.set_item(
        "actions",
        s.actions.iter().map(|a| a.to_vec()).collect::<Vec<_>>(),
    )?;
    out.set_item("descriptions", descriptions_dict(py, &r.descriptions)?)?;
    Ok(out)
}

/// A file under the shared reference folder (`$IMAGINE_SHARED`, else `shared/` beside the
/// checkout this module was built from).
#[pyfunction]
fn shared_file(rel: &str) -> PyResult<String> {
    reference_data::shared_file(rel)
        .map(|p| p.display().to_string())
        .map_err(PyFileNotFoundError::new_err)
}

/// The Rust world's own speed, for the benchmark: `worlds` worlds on the train goals, `steps`
/// steps each with seeded uniform actions, new episodes every 50 steps. `reward`: also write
/// each state and tokens, judge the goal as the env does (`"step"` or `"final"`) and describe the
/// scene at each episode's end; `None`: the
/// physics step alone. Returns world-steps per second (one thread, the interpreter released).
#[pyfunction]
#[pyo3(signature = (worlds, steps, seed=0, reward=Some("step")))]
fn rust_world_steps_per_second(
    py: Python<'_>,
    worlds: usize,
    steps: usize,
    seed: u64,
    reward: Option<&str>,
) -> PyResult<f64> {
    let judge_every_step = reward.map(every_step).transpose()?;
    if worlds == 0 || steps == 0 {
        return Err(PyValueError::new_err("worlds and steps: at least 1"));
    }
    let goals = goals_of("train", None)?;
    Ok(py.detach(|| {
        let mut rng = Rng::new(seed);
        let mut ws: Vec<World> = (0..worlds).map(|_| World::new()).collect();
        for (k, w) in ws.iter_mut().enumerate() {
            w.reset(&goals, Some(seed + k as u64), None, None);
        }
        let mut state = vec![0.0f32; STATE_DIM];
        let mut tokens = [0i64; MAX_TOKENS];
        let mut hits = 0usize;
        let start = std::time::Instant::now();
        for _ in 0..steps {
            for w in ws.iter_mut() {
                if w.over() {
                    w.reset(&goals, None, None, None);
                }
                let a = [
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ];
                match judge_every_step {
                    // The physics step alone, without the state kept up to date.
                    None => w.pg.as_mut().expect("reset above").step(a),
                    Some(_) => w.step(a),
                }
                if let Some(every) = judge_every_step {
                    hits += w.write(&mut state, &mut tokens, every || w.over()) as usize;
                    if w.over() {
                        // The descriptions the env puts in the info at an episode's end.
                        hits += w.descriptions().as_slice().len();
                    }
                }
            }
        }
        let s = start.elapsed().as_secs_f64();
        std::hint::black_box(hits);
        (worlds * steps) as f64 / s
    }))
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("GoalError", py.get_type::<GoalError>())?;
    m.add("ActionError", py.get_type::<ActionError>())?;
    m.add("EpisodeOverError", py.get_type::<EpisodeOverError>())?;
    m.add("SceneError", py.get_type::<SceneError>())?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add("STATE_DIM", STATE_DIM)?;
    m.add("ACTION_DIM", ACTION_DIM)?;
    m.add("EPISODE_STEPS", EPISODE_STEPS)?;
    m.add("ARENA", ARENA)?;
    m.add("MAX_TOKENS", MAX_TOKENS)?;
    m.add("VOCAB_SIZE", VOCAB_SIZE)?;
    m.add("VOCABULARY", vocabulary().to_vec())?;
    m.add("HAS_AGENT", cfg!(feature = "agent"))?;
    m.add_class::<Worlds>()?;
    m.add_class::<GoalGenerator>()?;
    m.add_function(wrap_pyfunction!(goal_set, m)?)?;
    m.add_function(wrap_pyfunction!(goal_split, m)?)?;
    m.add_function(wrap_pyfunction!(encode_tokens, m)?)?;
    m.add_function(wrap_pyfunction!(decode_tokens, m)?)?;
    m.add_function(wrap_pyfunction!(coverage_precision, m)?)?;
    m.add_function(wrap_pyfunction!(replay_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(shared_file, m)?)?;
    m.add_function(wrap_pyfunction!(rust_world_steps_per_second, m)?)?;
    #[cfg(feature = "agent")]
    agent::register(m)?;
    Ok(())
}
