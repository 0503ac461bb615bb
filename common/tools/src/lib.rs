//! The user tools that no role needs: rendering episodes (`render`), reading and remapping the
//! authors' trained agent (`authors_checkpoint`, `import`), deterministic batched evaluation of
//! a policy (`evaluation`), and the `playground` and `imagine-pretrain-or` binaries.

pub mod authors_checkpoint;
pub mod evaluation;
pub mod import;
pub mod render;
