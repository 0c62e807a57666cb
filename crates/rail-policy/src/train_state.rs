//! The training state a checkpoint directory keeps under `train_state/` so that `rail train
//! --resume` continues a run exactly: the raw weights and the AdamW moments in burnpack (which
//! persists parameter ids, the key of the optimiser state; SafeTensors does not), the exact
//! positions of the run's random streams, and a JSON record written last.

use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::{BurnpackStore, ModuleSnapshot};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::PolicyError;

/// Folder of a checkpoint directory holding the training state.
pub const TRAIN_STATE_DIR: &str = "train_state";
const MODEL_FILE: &str = "model.bpk";
const OPTIMIZER_FILE: &str = "optimizer.bpk";
const STATE_FILE: &str = "state.json";

/// The exact position of a ChaCha8 stream (`word_pos` as a decimal string: JSON numbers are
/// not exact beyond 2^53).
#[derive(Serialize, Deserialize)]
pub struct RngState {
    seed: Vec<u8>,
    stream: u64,
    word_pos: String,
}

impl RngState {
    /// Where `rng` stands.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed().to_vec(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// A stream at the saved position.
    pub fn restore(&self) -> Result<ChaCha8Rng, PolicyError> {
        let seed: [u8; 32] = self
            .seed
            .as_slice()
            .try_into()
            .map_err(|_| PolicyError::Checkpoint("train_state: an rng seed is not 32 bytes".into()))?;
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|_| PolicyError::Checkpoint("train_state: an rng word_pos is not an integer".into()))?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// Writes the raw training weights, the optimiser state and then `state` into
/// `dir/train_state/` (the JSON last, through a rename, so it always describes complete
/// weight files).
pub(crate) fn save<M: Module>(
    dir: &Path,
    model: &M,
    optim: &ModuleOptimizer,
    state: &impl Serialize,
) -> Result<(), PolicyError> {
    let state_dir = dir.join(TRAIN_STATE_DIR);
    std::fs::create_dir_all(&state_dir)?;
    use crate::checkpoint::write_then_rename;
    write_then_rename(&state_dir.join(MODEL_FILE), |tmp| {
        let mut store = BurnpackStore::from_file(tmp).overwrite(true);
        model
            .save_into(&mut store)
            .map_err(|e| PolicyError::Checkpoint(format!("writing {TRAIN_STATE_DIR}/{MODEL_FILE}: {e}")))
    })?;
    write_then_rename(&state_dir.join(OPTIMIZER_FILE), |tmp| {
        optim
            .save(tmp)
            .map_err(|e| PolicyError::Checkpoint(format!("writing {TRAIN_STATE_DIR}/{OPTIMIZER_FILE}: {e}")))
    })?;
    let json = serde_json::to_string(state)?;
    write_then_rename(&state_dir.join(STATE_FILE), |tmp| Ok(std::fs::write(tmp, &json)?))
}

/// Reads `dir/train_state/state.json`: a missing file is [`PolicyError::NotFound`], one that
/// does not parse (or is not a state this crate wrote) is named as corrupt.
pub(crate) fn read_state<T: DeserializeOwned>(dir: &Path) -> Result<T, PolicyError> {
    let path = dir.join(TRAIN_STATE_DIR).join(STATE_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(PolicyError::NotFound(format!(
                "{} (was the run saved by rail train?)",
                path.display()
            )))
        }
        Err(e) => return Err(PolicyError::Checkpoint(format!("{}: {e}", path.display()))),
    };
    serde_json::from_str(&text).map_err(|e| PolicyError::Checkpoint(format!("{} is corrupt: {e}", path.display())))
}

/// Restores a trainer's raw weights (adopting the saved parameter ids) and optimiser state
/// from `dir/train_state/` in place; every tensor must match.
pub(crate) fn restore<M: Module>(
    dir: &Path,
    model: &mut Option<M>,
    optim: &mut ModuleOptimizer,
) -> Result<(), PolicyError> {
    let state_dir = dir.join(TRAIN_STATE_DIR);
    let mut m = model.take().expect("a trainer always holds its model");
    let mut store = BurnpackStore::from_file(state_dir.join(MODEL_FILE)).validate(true);
    let result = m
        .load_from(&mut store)
        .map_err(|e| PolicyError::Checkpoint(format!("{TRAIN_STATE_DIR}/{MODEL_FILE}: {e}")))?;
    if !result.errors.is_empty() || !result.missing.is_empty() || !result.unused.is_empty() {
        return Err(PolicyError::Checkpoint(format!(
            "{TRAIN_STATE_DIR}/{MODEL_FILE} does not match the config: {} errors, {} missing, {} unexpected tensors",
            result.errors.len(),
            result.missing.len(),
            result.unused.len()
        )));
    }
    *model = Some(m);
    let fresh = std::mem::replace(optim, burn::optim::AdamWConfig::new().init());
    *optim = fresh
        .load(state_dir.join(OPTIMIZER_FILE))
        .map_err(|e| PolicyError::Checkpoint(format!("{TRAIN_STATE_DIR}/{OPTIMIZER_FILE}: {e}")))?;
    Ok(())
}

/// Refuses to resume a run of type `want` from a state saved by a run of type `found`.
pub(crate) fn check_kind(dir: &Path, found: &str, want: &str) -> Result<(), PolicyError> {
    if found != want {
        return Err(PolicyError::Checkpoint(format!(
            "{}: a {found:?} run, not {want}",
            dir.display()
        )));
    }
    Ok(())
}

/// Frames of a dataset: what a saved run records to recognise its dataset on resume.
pub(crate) fn dataset_frames(dataset: &crate::dataset::Dataset) -> usize {
    dataset.episodes.iter().map(|e| e.action.len()).sum()
}

/// Refuses to resume on a dataset other than the saved run's (by frame count).
pub(crate) fn check_dataset(dataset: &crate::dataset::Dataset, saved_frames: usize) -> Result<(), PolicyError> {
    let frames = dataset_frames(dataset);
    if frames != saved_frames {
        return Err(PolicyError::Input(format!(
            "the dataset has {frames} frames, the saved run was trained on {saved_frames}"
        )));
    }
    Ok(())
}
