//! Parameter export/import: burnpack records to and from bytes and files, and inference copies.
//!
//! Records are matched by parameter path, so bytes exported from one instance load into any
//! freshly built module of the same architecture (different `ParamId`s are fine).

use std::path::Path;

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;

/// Errors of parameter export/import.
#[derive(Debug, thiserror::Error)]
pub enum NetIoError {
    /// The bytes are not a valid burnpack record, or do not fit the module (shape or missing tensor).
    #[error("parameter record error: {0}")]
    Record(String),
    /// Reading or writing a file failed.
    #[error("parameter file error: {0}")]
    Io(#[from] std::io::Error),
}

impl From<burn::store::RecordError> for NetIoError {
    fn from(e: burn::store::RecordError) -> Self {
        NetIoError::Record(e.to_string())
    }
}

/// Serialise a module's parameters to burnpack bytes (the module itself is left untouched).
pub fn to_bytes<M: Module>(module: &M) -> Result<Vec<u8>, NetIoError> {
    Ok(module.valid().into_record().into_bytes()?.to_vec())
}

/// Load burnpack bytes into `module` (same architecture), returning the loaded module.
///
/// Bad bytes and mismatching shapes give `Err`, never a panic.
pub fn load_bytes<M: Module>(module: M, bytes: &[u8]) -> Result<M, NetIoError> {
    // burnpack's reader is not guaranteed panic-free on arbitrary input: guard it.
    let owned = bytes.to_vec();
    let rec = std::panic::catch_unwind(move || {
        ModuleRecord::from_bytes(Bytes::from_bytes_vec(owned))
    })
    .map_err(|_| NetIoError::Record("burnpack reader panicked on malformed bytes".into()))??;
    Ok(module.try_load_record(rec)?)
}

/// Write a module's parameters to a burnpack file.
pub fn save_file<M: Module>(module: &M, path: impl AsRef<Path>) -> Result<(), NetIoError> {
    std::fs::write(path, to_bytes(module)?)?;
    Ok(())
}

/// Load a burnpack file into `module` (same architecture).
pub fn load_file<M: Module>(module: M, path: impl AsRef<Path>) -> Result<M, NetIoError> {
    let bytes = std::fs::read(path)?;
    load_bytes(module, &bytes)
}

/// A copy for acting/inference: no autodiff, tensors on the plain (inner) device. Inputs for it
/// must be created on the plain device (e.g. `Device::flex()`, not `.autodiff()`).
pub fn inference_copy<M: Module>(module: &M) -> M {
    module.valid()
}

/// Collects parameter ids in visiting order.
struct Ids(Vec<u64>);

impl burn::module::ModuleVisitor for Ids {
    fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<burn::tensor::Tensor<D>>) {
        self.0.push(p.id.val());
    }
}

/// Sets parameter ids in visiting order.
struct SetIds(std::vec::IntoIter<u64>);

impl burn::module::ModuleMapper for SetIds {
    fn map_float<const D: usize>(
        &mut self,
        mut p: burn::module::Param<burn::tensor::Tensor<D>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D>> {
        if let Some(id) = self.0.next() {
            p.id = burn::module::ParamId::from(id);
        }
        p
    }
}

/// A module's parameter ids in visiting order (optimiser state is keyed by them).
pub fn param_ids<M: Module>(m: &M) -> Vec<u64> {
    let mut v = Ids(Vec::new());
    m.visit(&mut v);
    v.0
}

/// Give a module's parameters the ids `ids` (visiting order), so that optimiser state saved
/// with those ids applies to a freshly loaded module.
pub fn set_param_ids<M: Module>(m: M, ids: Vec<u64>) -> M {
    m.map(&mut SetIds(ids.into_iter()))
}

/// Adam as every trained network of the project uses it: β 0.9 / 0.999, ε 1e-8 (PyTorch's
/// defaults, spec §7.1 and §8; burn's own default ε is 1e-5).
pub fn adam() -> burn::optim::ModuleOptimizer {
    burn::optim::AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .init()
}

/// A trained module as a checkpoint keeps it: its parameters, its optimiser's state and the
/// parameter ids that state is keyed by (a fresh module gets these ids back on restore).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainingState {
    /// Burnpack parameter bytes.
    pub params: Vec<u8>,
    /// The optimiser's state (burn's own bytes).
    pub optimizer: Vec<u8>,
    /// Parameter ids in visiting order.
    pub param_ids: Vec<u64>,
}

impl TrainingState {
    /// Capture `module` and `optimizer`.
    pub fn save<M: Module>(
        module: &M,
        optimizer: &burn::optim::ModuleOptimizer,
    ) -> Result<TrainingState, NetIoError> {
        Ok(TrainingState {
            params: to_bytes(module)?,
            optimizer: optimizer
                .into_bytes()
                .map_err(|e| NetIoError::Record(format!("optimiser state: {e}")))?
                .to_vec(),
            param_ids: param_ids(module),
        })
    }

    /// Load the parameters into `fresh` (same architecture) and rebuild the optimiser; bad bytes
    /// are errors, never panics.
    pub fn restore<M: Module>(
        &self,
        fresh: M,
    ) -> Result<(M, burn::optim::ModuleOptimizer), NetIoError> {
        let module = load_bytes(fresh, &self.params)?;
        let n = param_ids(&module).len();
        if n != self.param_ids.len() {
            return Err(NetIoError::Record(format!(
                "{} parameter ids for a module with {n} parameters",
                self.param_ids.len()
            )));
        }
        let owned = self.optimizer.clone();
        // burn's optimiser reader is not guaranteed panic-free on arbitrary input: guard it.
        let optimizer =
            std::panic::catch_unwind(move || adam().from_bytes(Bytes::from_bytes_vec(owned)))
                .map_err(|_| {
                    NetIoError::Record("optimiser reader panicked on malformed bytes".into())
                })?
                .map_err(|e| NetIoError::Record(format!("optimiser state: {e}")))?;
        Ok((set_param_ids(module, self.param_ids.clone()), optimizer))
    }
}

/// Whether every parameter of `module` is finite (received parameters are checked: a NaN
/// would poison every network that trains on their outputs).
pub fn all_finite<M: Module>(module: &M) -> bool {
    struct Finite(bool);
    impl burn::module::ModuleVisitor for Finite {
        fn visit_float<const D: usize>(
            &mut self,
            p: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            if self.0 {
                let v = p.val().into_data();
                self.0 = v.iter::<f32>().all(|x| x.is_finite());
            }
        }
    }
    let mut f = Finite(true);
    module.visit(&mut f);
    f.0
}

/// Every float parameter of `module`, flattened in visiting order (for comparing two copies of a
/// network, e.g. across devices).
pub fn flat_params<M: Module>(module: &M) -> Vec<f32> {
    struct Flat(Vec<f32>);
    impl burn::module::ModuleVisitor for Flat {
        fn visit_float<const D: usize>(
            &mut self,
            p: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            let v = p.val().into_data().convert::<f32>();
            self.0.extend(v.iter::<f32>());
        }
    }
    let mut f = Flat(Vec::new());
    module.visit(&mut f);
    f.0
}
