//! The authors' trained agent (paper-era run, epoch 160), converted to safetensors in
//! `../shared/data/authors_checkpoint/`: reading the tensors with the `safetensors` crate,
//! checking names and shapes, and remapping them to our layout.
//!
//! Two things differ from our layout (the checkpoint's README): the run spelled the type
//! "cameleon", which sorts to one-hot index 4 instead of our "chameleon" at 8, and its
//! vocabulary has "center" and "cat" swapped (and "cameleon"). We permute the one-hot positions
//! of the 84-float per-object input (object block and its Δ block: input columns of the first
//! per-object layers, output rows of the attention casts) and the LSTM input columns. After
//! remapping, every tensor is in PyTorch `[out, in]` layout under the PyTorch name.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use imagine_env::grammar::{N_TYPES, TYPE_NAMES, VOCAB_SIZE, vocabulary};
use imagine_env::playground::{BODY_DIM, N_OBJECTS, OBJ_DIM, OBS_DIM, STATE_DIM, obj_offset};

/// A dense f32 tensor with its shape (row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// Shape, PyTorch order (`[out, in]` for weights).
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

/// Named tensors of one checkpoint file.
pub type Tensors = HashMap<String, Tensor>;

/// Why a checkpoint could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, std::io::Error),
    /// The file is not valid safetensors.
    #[error("{}: not a safetensors file: {}", .0.display(), .1)]
    Format(PathBuf, String),
    /// A tensor the network needs is absent.
    #[error("{}: tensor {name:?} is missing", file.display())]
    Missing {
        /// File.
        file: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A tensor has the wrong shape or dtype.
    #[error("{}: tensor {name:?} has shape {found:?}, expected {expected:?}", file.display())]
    Shape {
        /// File.
        file: PathBuf,
        /// Tensor name.
        name: String,
        /// Expected shape.
        expected: Vec<usize>,
        /// Found shape.
        found: Vec<usize>,
    },
    /// A tensor is not float32.
    #[error("{}: tensor {name:?} has dtype {found}, expected F32", file.display())]
    Dtype {
        /// File.
        file: PathBuf,
        /// Tensor name.
        name: String,
        /// Found dtype.
        found: String,
    },
    /// reference.json is missing a field or has a bad value.
    #[error("{}: {}", .0.display(), .1)]
    Reference(PathBuf, String),
}

/// Expected tensors of `actor.safetensors` (PyTorch names and `[out, in]` shapes).
pub const ACTOR_TENSORS: [(&str, &[usize]); 10] = [
    ("fc_cast.fc_layers.0.weight", &[84, 100]),
    ("fc_cast.fc_layers.0.bias", &[84]),
    ("fc_actor.fc_layers.0.weight", &[256, 84]),
    ("fc_actor.fc_layers.0.bias", &[256]),
    ("fc_actor.fc_layers.1.weight", &[252, 256]),
    ("fc_actor.fc_layers.1.bias", &[252]),
    ("fc_pi.fc_layers.0.weight", &[256, 252]),
    ("fc_pi.fc_layers.0.bias", &[256]),
    ("fc_pi.fc_layers.1.weight", &[3, 256]),
    ("fc_pi.fc_layers.1.bias", &[3]),
];

/// Expected tensors of `reward_function.safetensors`.
pub const REWARD_TENSORS: [(&str, &[usize]); 16] = [
    ("lstm.weight_ih_l0", &[400, 51]),
    ("lstm.weight_hh_l0", &[400, 100]),
    ("lstm.bias_ih_l0", &[400]),
    ("lstm.bias_hh_l0", &[400]),
    ("fc_cast.fc_layers.0.weight", &[84, 100]),
    ("fc_cast.fc_layers.0.bias", &[84]),
    ("fc_reward.fc_layers.0.weight", &[100, 84]),
    ("fc_reward.fc_layers.0.bias", &[100]),
    ("fc_reward.fc_layers.1.weight", &[1, 100]),
    ("fc_reward.fc_layers.1.bias", &[1]),
    ("or_model.fc1.weight", &[16, 3]),
    ("or_model.fc1.bias", &[16]),
    ("or_model.fc2.weight", &[16, 16]),
    ("or_model.fc2.bias", &[16]),
    ("or_model.fc3.weight", &[1, 16]),
    ("or_model.fc3.bias", &[1]),
];

/// Read the tensors named in `expected` from a safetensors file, checking dtype and shape.
pub fn read_tensors(path: &Path, expected: &[(&str, &[usize])]) -> Result<Tensors, ImportError> {
    let bytes = std::fs::read(path).map_err(|e| ImportError::Io(path.to_path_buf(), e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| ImportError::Format(path.to_path_buf(), e.to_string()))?;
    let mut out = Tensors::new();
    for &(name, shape) in expected {
        let view = st.tensor(name).map_err(|_| ImportError::Missing {
            file: path.to_path_buf(),
            name: name.to_string(),
        })?;
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(ImportError::Dtype {
                file: path.to_path_buf(),
                name: name.to_string(),
                found: format!("{:?}", view.dtype()),
            });
        }
        if view.shape() != shape {
            return Err(ImportError::Shape {
                file: path.to_path_buf(),
                name: name.to_string(),
                expected: shape.to_vec(),
                found: view.shape().to_vec(),
            });
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        out.insert(
            name.to_string(),
            Tensor {
                shape: shape.to_vec(),
                data,
            },
        );
    }
    Ok(out)
}

/// How the checkpoint's one-hot and vocabulary positions map to ours.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Remap {
    /// For our type index k, the checkpoint's one-hot index.
    pub type_from: [usize; N_TYPES],
    /// For our vocabulary index w, the checkpoint's LSTM input column.
    pub vocab_from: [usize; VOCAB_SIZE],
}

fn checkpoint_spelling(name: &str) -> &str {
    if name == "chameleon" {
        "cameleon"
    } else {
        name
    }
}

impl Remap {
    /// Build the maps from the checkpoint's `type_one_hot_order` and `vocabulary_word_to_index`.
    pub fn new(
        type_order: &[String],
        word_to_index: &HashMap<String, usize>,
    ) -> Result<Remap, String> {
        let mut type_from = [0; N_TYPES];
        if type_order.len() != N_TYPES {
            return Err(format!(
                "type_one_hot_order has {} entries, expected {N_TYPES}",
                type_order.len()
            ));
        }
        for (k, ours) in TYPE_NAMES.iter().enumerate() {
            let theirs = checkpoint_spelling(ours);
            type_from[k] = type_order
                .iter()
                .position(|t| t == theirs)
                .ok_or_else(|| format!("type_one_hot_order lacks {theirs:?}"))?;
        }
        let mut vocab_from = [0; VOCAB_SIZE];
        for (w, word) in vocabulary().iter().enumerate() {
            let theirs = checkpoint_spelling(word);
            let i = *word_to_index
                .get(theirs)
                .ok_or_else(|| format!("vocabulary_word_to_index lacks {theirs:?}"))?;
            if i >= VOCAB_SIZE {
                return Err(format!(
                    "vocabulary index {i} for {theirs:?} is out of range"
                ));
            }
            vocab_from[w] = i;
        }
        Ok(Remap {
            type_from,
            vocab_from,
        })
    }

    /// For each position of our 84-float per-object input, the checkpoint's position.
    pub fn per_object_from(&self) -> [usize; 84] {
        let mut m = [0; 84];
        for (j, v) in m.iter_mut().enumerate() {
            *v = j;
        }
        // [body 3, Δbody 3, obj 39, Δobj 39]: the one-hot blocks start at 6 and 45.
        for start in [2 * BODY_DIM, 2 * BODY_DIM + OBJ_DIM] {
            for k in 0..N_TYPES {
                m[start + k] = start + self.type_from[k];
            }
        }
        m
    }

    /// For each position of our 240-float state, the checkpoint's position.
    pub fn state_from(&self) -> [usize; STATE_DIM] {
        let mut m = [0; STATE_DIM];
        for (j, v) in m.iter_mut().enumerate() {
            *v = j;
        }
        for half in [0, OBS_DIM] {
            for i in 0..N_OBJECTS {
                let b = half + obj_offset(i);
                for k in 0..N_TYPES {
                    m[b + k] = b + self.type_from[k];
                }
            }
        }
        m
    }

    /// A checkpoint-layout state in our layout.
    pub fn state_to_ours(&self, theirs: &[f64]) -> [f64; STATE_DIM] {
        let from = self.state_from();
        let mut out = [0.0; STATE_DIM];
        for j in 0..STATE_DIM {
            out[j] = theirs[from[j]];
        }
        out
    }

    /// Permute the one-hot positions of the attention cast's outputs and of the first
    /// per-object layer's inputs (`first`), shared by the actor and the reward function.
    fn per_object_layers(&self, t: &mut Tensors, first: &str) {
        let m = self.per_object_from();
        for name in ["fc_cast.fc_layers.0.weight", "fc_cast.fc_layers.0.bias"] {
            permute_rows(t.get_mut(name).expect("checked on read"), &m);
        }
        permute_cols(t.get_mut(first).expect("checked on read"), &m);
    }

    /// Apply the remapping to the actor tensors in place.
    pub fn actor(&self, t: &mut Tensors) {
        self.per_object_layers(t, "fc_actor.fc_layers.0.weight");
    }

    /// Apply the remapping to the reward-function tensors in place.
    pub fn reward(&self, t: &mut Tensors) {
        self.per_object_layers(t, "fc_reward.fc_layers.0.weight");
        permute_cols(
            t.get_mut("lstm.weight_ih_l0").expect("checked on read"),
            &self.vocab_from,
        );
    }
}

/// new row j = old row from[j] (a 1-D tensor is a column of rows).
fn permute_rows(t: &mut Tensor, from: &[usize]) {
    let rows = t.shape[0];
    let cols = t.data.len() / rows;
    assert_eq!(rows, from.len());
    let old = t.data.clone();
    for (j, &f) in from.iter().enumerate() {
        t.data[j * cols..(j + 1) * cols].copy_from_slice(&old[f * cols..(f + 1) * cols]);
    }
}

/// new column j = old column from[j].
fn permute_cols(t: &mut Tensor, from: &[usize]) {
    let cols = t.shape[1];
    assert_eq!(cols, from.len());
    let old = t.data.clone();
    for r in 0..t.shape[0] {
        for (j, &f) in from.iter().enumerate() {
            t.data[r * cols + j] = old[r * cols + f];
        }
    }
}

/// One reference state of `reference.json`, converted to our layout.
#[derive(Clone, Debug)]
pub struct ReferenceState {
    /// Goal string.
    pub goal: String,
    /// The 240-float state, in our layout.
    pub state: [f64; STATE_DIM],
    /// The actor's deterministic action.
    pub actor_action: [f64; 3],
    /// The reward function's output probability.
    pub reward_probability: f64,
}

/// The whole checkpoint: remapped tensors plus the reference outputs.
#[derive(Clone, Debug)]
pub struct AuthorsCheckpoint {
    /// Actor tensors in our layout.
    pub actor: Tensors,
    /// Reward-function tensors (LSTM, cast, per-object net, OR net) in our layout.
    pub reward: Tensors,
    /// The remapping that was applied.
    pub remap: Remap,
    /// Reference embeddings: goal → 100 floats.
    pub goal_embeddings: Vec<(String, Vec<f64>)>,
    /// Reference states with the actor's action and the reward probability.
    pub states: Vec<ReferenceState>,
}

fn field<'a>(
    v: &'a serde_json::Value,
    key: &str,
    file: &Path,
) -> Result<&'a serde_json::Value, ImportError> {
    v.get(key)
        .ok_or_else(|| ImportError::Reference(file.to_path_buf(), format!("missing field {key:?}")))
}

fn floats(v: &serde_json::Value, what: &str, file: &Path) -> Result<Vec<f64>, ImportError> {
    v.as_array()
        .and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>())
        .ok_or_else(|| {
            ImportError::Reference(
                file.to_path_buf(),
                format!("{what}: expected an array of numbers"),
            )
        })
}

impl AuthorsCheckpoint {
    /// Load `actor.safetensors`, `reward_function.safetensors` and `reference.json` from `dir`
    /// and remap them to our layout.
    pub fn load(dir: &Path) -> Result<AuthorsCheckpoint, ImportError> {
        let ref_path = dir.join("reference.json");
        let text =
            std::fs::read_to_string(&ref_path).map_err(|e| ImportError::Io(ref_path.clone(), e))?;
        let r: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            ImportError::Reference(ref_path.clone(), format!("malformed JSON: {e}"))
        })?;
        let bad = |m: String| ImportError::Reference(ref_path.clone(), m);
        let type_order: Vec<String> = field(&r, "type_one_hot_order", &ref_path)?
            .as_array()
            .and_then(|a| a.iter().map(|x| x.as_str().map(String::from)).collect())
            .ok_or_else(|| bad("type_one_hot_order: expected an array of strings".into()))?;
        let vocab: HashMap<String, usize> = field(&r, "vocabulary_word_to_index", &ref_path)?
            .as_object()
            .and_then(|o| {
                o.iter()
                    .map(|(k, v)| v.as_u64().map(|i| (k.clone(), i as usize)))
                    .collect()
            })
            .ok_or_else(|| bad("vocabulary_word_to_index: expected {word: index}".into()))?;
        let remap = Remap::new(&type_order, &vocab).map_err(bad)?;

        let mut actor = read_tensors(&dir.join("actor.safetensors"), &ACTOR_TENSORS)?;
        let mut reward = read_tensors(&dir.join("reward_function.safetensors"), &REWARD_TENSORS)?;
        remap.actor(&mut actor);
        remap.reward(&mut reward);

        let mut goal_embeddings = Vec::new();
        let emb = field(&r, "goal_embeddings", &ref_path)?
            .as_object()
            .ok_or_else(|| bad("goal_embeddings: expected {goal: [100 floats]}".into()))?;
        for (g, v) in emb {
            goal_embeddings.push((
                g.clone(),
                floats(v, &format!("goal_embeddings[{g:?}]"), &ref_path)?,
            ));
        }
        let mut states = Vec::new();
        let list = field(&r, "states", &ref_path)?
            .as_array()
            .ok_or_else(|| bad("states: expected an array".into()))?;
        for (i, s) in list.iter().enumerate() {
            let goal = field(s, "goal", &ref_path)?
                .as_str()
                .ok_or_else(|| bad(format!("states[{i}].goal: expected a string")))?
                .to_string();
            let st = floats(
                field(s, "state", &ref_path)?,
                &format!("states[{i}].state"),
                &ref_path,
            )?;
            if st.len() != STATE_DIM {
                return Err(bad(format!(
                    "states[{i}].state: {} floats, expected 240",
                    st.len()
                )));
            }
            let a = floats(
                field(s, "actor_action", &ref_path)?,
                &format!("states[{i}].actor_action"),
                &ref_path,
            )?;
            if a.len() != 3 {
                return Err(bad(format!("states[{i}].actor_action: expected 3 floats")));
            }
            let p = field(s, "reward_probability", &ref_path)?
                .as_f64()
                .ok_or_else(|| bad(format!("states[{i}].reward_probability: expected a number")))?;
            states.push(ReferenceState {
                goal,
                state: remap.state_to_ours(&st),
                actor_action: [a[0], a[1], a[2]],
                reward_probability: p,
            });
        }
        Ok(AuthorsCheckpoint {
            actor,
            reward,
            remap,
            goal_embeddings,
            states,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_env::reference_data::shared_file;
    use imagine_env::social_partner::describe_state;

    fn dir() -> PathBuf {
        shared_file("data/authors_checkpoint").expect("authors checkpoint")
    }

    #[test]
    fn remap_moves_chameleon_and_the_swapped_words() {
        let ck = AuthorsCheckpoint::load(&dir()).unwrap();
        let cham = TYPE_NAMES.iter().position(|t| *t == "chameleon").unwrap();
        assert_eq!(cham, 8);
        assert_eq!(ck.remap.type_from[cham], 4);
        let carnivorous = TYPE_NAMES.iter().position(|t| *t == "carnivorous").unwrap();
        assert_eq!(ck.remap.type_from[carnivorous], 5);
        assert_eq!(ck.remap.type_from[0], 0);
        assert_eq!(ck.remap.type_from[31], 31);
        let w = |s: &str| vocabulary().iter().position(|x| x == s).unwrap();
        assert_eq!(ck.remap.vocab_from[w("cat")], 13);
        assert_eq!(ck.remap.vocab_from[w("center")], 12);
        assert_eq!(ck.remap.vocab_from[w("chameleon")], 9);
        assert_eq!(ck.states.len(), 24);
        assert_eq!(ck.goal_embeddings.len(), 8);
    }

    #[test]
    fn remapped_reference_states_read_back_the_listed_types() {
        // The states' one-hots, once in our layout, must name the types reference.json lists.
        let path = dir().join("reference.json");
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let ck = AuthorsCheckpoint::load(&dir()).unwrap();
        for (s, v) in ck.states.iter().zip(r["states"].as_array().unwrap()) {
            let types: Vec<&str> = v["types"]
                .as_array()
                .unwrap()
                .iter()
                .map(|t| t.as_str().unwrap())
                .collect();
            for (i, t) in types.iter().enumerate() {
                let b = obj_offset(i);
                let k = (0..N_TYPES).find(|&k| s.state[b + k] == 1.0).unwrap();
                assert_eq!(checkpoint_spelling(TYPE_NAMES[k]), *t);
            }
            describe_state(&s.state).expect("describable");
        }
    }

    #[test]
    fn permutations_move_whole_rows_and_columns() {
        let mut t = Tensor {
            shape: vec![3, 2],
            data: vec![0., 1., 2., 3., 4., 5.],
        };
        permute_rows(&mut t, &[2, 0, 1]);
        assert_eq!(t.data, vec![4., 5., 0., 1., 2., 3.]);
        permute_cols(&mut t, &[1, 0]);
        assert_eq!(t.data, vec![5., 4., 1., 0., 3., 2.]);
    }

    #[test]
    fn missing_tensor_and_wrong_shape_give_clear_errors() {
        let tmp = std::env::temp_dir().join(format!("imagine-import-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        // A file with one tensor of the wrong shape and none of the others.
        let data = vec![0u8; 4 * 84 * 99];
        let view =
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![84, 99], &data)
                .unwrap();
        let path = tmp.join("actor.safetensors");
        safetensors::serialize_to_file([("fc_cast.fc_layers.0.weight", view)], None, &path)
            .unwrap();
        let e = read_tensors(&path, &ACTOR_TENSORS).unwrap_err().to_string();
        assert!(
            e.ends_with(
                "tensor \"fc_cast.fc_layers.0.weight\" has shape [84, 99], expected [84, 100]"
            ),
            "{e}"
        );
        let e = read_tensors(&path, &ACTOR_TENSORS[2..])
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("tensor \"fc_actor.fc_layers.0.weight\" is missing"),
            "{e}"
        );
        std::fs::write(&path, b"garbage").unwrap();
        let e = read_tensors(&path, &ACTOR_TENSORS).unwrap_err().to_string();
        assert!(e.contains("not a safetensors file"), "{e}");
        std::fs::remove_dir_all(&tmp).ok();
    }
}
