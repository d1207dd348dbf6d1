//! Checkpoints: weights in safetensors plus a JSON manifest (architecture,
//! normalisation, dt, training configuration, data provenance). The model id
//! is SHA-256 over the weight bytes and the manifest (with its id field
//! empty), so any change to either changes the id and a mismatched pair is
//! refused on load.
//!
//! This file holds the crate's only file I/O: reading, and writing
//! atomically (temporary file, fsync, rename), a checkpoint directory.

use crate::error::ModelError;
use crate::model::{Architecture, Layer, Mlp, Model, Normalization};
use grip_proto::{ModelId, SCHEMA_VERSION};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The weights' file in a checkpoint directory (safetensors, f32).
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// The manifest's file in a checkpoint directory (JSON).
pub const MANIFEST_FILE: &str = "manifest.json";

/// A checkpoint's manifest: everything about the weights but the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// grip's schema version (`grip_proto::SCHEMA_VERSION`); a checkpoint of
    /// another is refused on load.
    pub schema_version: u32,
    /// Empty while hashing; filled by [`Checkpoint::new`].
    pub model_id: String,
    /// The model's architecture ([`Checkpoint::new`] takes it from the model).
    pub architecture: Architecture,
    /// The model's normalisation (taken from the model likewise).
    pub normalization: Normalization,
    /// Nominal step of the training data (s); predictions accept any dt.
    pub dt: f64,
    /// Per-state-dimension variance of the batch-FE residual on validation
    /// data: a calibrated default for the RLS measurement noise R.
    pub residual_variance: Vec<f64>,
    /// Training configuration as the trainer recorded it.
    pub training: serde_json::Value,
    /// Where the data came from (files, generators, seeds).
    pub data: serde_json::Value,
}

impl Manifest {
    /// The manifest of `model` at this schema: its architecture and
    /// normalisation, the data's step `dt`, the residual variance, and no
    /// training or data record (set them by struct update where known).
    pub fn for_model(model: &Model, dt: f64, residual_variance: Vec<f64>) -> Self {
        Manifest {
            schema_version: SCHEMA_VERSION,
            model_id: String::new(),
            architecture: model.arch.clone(),
            normalization: model.norm.clone(),
            dt,
            residual_variance,
            training: serde_json::Value::Null,
            data: serde_json::Value::Null,
        }
    }
}

/// A model with its manifest and identity.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// The manifest, `model_id` filled in.
    pub manifest: Manifest,
    /// The model the weights file holds.
    pub model: Model,
    id: ModelId,
}

/// `mlp<m>.layer<l>.<part>` for the MLPs (bases, then the average), and
/// `trunk.layer<l>.<part>` for a shared trunk; `None` is the trunk.
fn tensor_name(mlp: Option<usize>, layer: usize, part: &str) -> String {
    match mlp {
        Some(m) => format!("mlp{m:02}.layer{layer}.{part}"),
        None => format!("trunk.layer{layer}.{part}"),
    }
}

/// Every MLP holding weights with its tensor-name slot, in [`Model::weights`] order.
fn slots(model: &Model) -> impl Iterator<Item = (Option<usize>, &Mlp)> {
    model.trunk.iter().map(|t| (None, t)).chain(model.mlps().enumerate().map(|(m, mlp)| (Some(m), mlp)))
}

fn encode_weights(model: &Model) -> Result<Vec<u8>, ModelError> {
    let mut bytes: BTreeMap<String, (Vec<usize>, Vec<u8>)> = BTreeMap::new();
    for (m, mlp) in slots(model) {
        for (l, layer) in mlp.layers.iter().enumerate() {
            // On disk `outputs x inputs`, as PyTorch's nn.Linear keeps it.
            let (i, o) = (layer.inputs, layer.outputs);
            let w: Vec<u8> =
                (0..o).flat_map(|r| (0..i).map(move |c| (r, c))).flat_map(|(r, c)| layer.weight[c * o + r].to_le_bytes()).collect();
            let b: Vec<u8> = layer.bias.iter().flat_map(|v| v.to_le_bytes()).collect();
            bytes.insert(tensor_name(m, l, "weight"), (vec![layer.outputs, layer.inputs], w));
            bytes.insert(tensor_name(m, l, "bias"), (vec![layer.outputs], b));
        }
    }
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(name, (shape, data))| {
            TensorView::new(Dtype::F32, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| ModelError::Checkpoint(format!("tensor {name}: {e}")))
        })
        .collect::<Result<_, _>>()?;
    safetensors::serialize(views, None).map_err(|e| ModelError::Checkpoint(e.to_string()))
}

fn decode_weights(arch: &Architecture, norm: Normalization, data: &[u8]) -> Result<Model, ModelError> {
    let st = SafeTensors::deserialize(data).map_err(|e| ModelError::Checkpoint(format!("weights: {e}")))?;
    let mut model = Model::zeros(arch.clone())?;
    model.norm = norm;
    let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>, ModelError> {
        let t = st.tensor(name).map_err(|e| ModelError::Checkpoint(format!("weights: tensor {name}: {e}")))?;
        if t.dtype() != Dtype::F32 || t.shape() != shape {
            return Err(ModelError::Checkpoint(format!(
                "weights: tensor {name} is {:?} {:?}, expected F32 {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    };
    let expected = (model.arch.num_mlps() * model.arch.layer_dims().len() + model.arch.trunk_dims().len()) * 2;
    if st.len() != expected {
        return Err(ModelError::Checkpoint(format!("weights: {} tensors, the architecture has {expected}", st.len())));
    }
    let names: Vec<Option<usize>> = slots(&model).map(|(m, _)| m).collect();
    for (m, mlp) in names.into_iter().zip(model.weights_mut()) {
        for (l, Layer { inputs, outputs, weight, bias }) in mlp.layers.iter_mut().enumerate() {
            let disk = read(&tensor_name(m, l, "weight"), &[*outputs, *inputs])?;
            let (i, o) = (*inputs, *outputs);
            *weight = (0..i).flat_map(|c| (0..o).map(move |r| (r, c))).map(|(r, c)| disk[r * i + c]).collect();
            *bias = read(&tensor_name(m, l, "bias"), &[*outputs])?;
        }
    }
    model.validate()?;
    Ok(model)
}

fn digest(weights: &[u8], manifest: &Manifest) -> Result<ModelId, ModelError> {
    let mut unsigned = manifest.clone();
    unsigned.model_id.clear();
    let json = serde_json::to_vec(&unsigned).map_err(|e| ModelError::Checkpoint(e.to_string()))?;
    let mut h = Sha256::new();
    h.update((weights.len() as u64).to_le_bytes());
    h.update(weights);
    h.update(&json);
    Ok(ModelId::from_digest(&h.finalize()))
}

impl Checkpoint {
    /// Stamps the manifest with the model's id.
    pub fn new(model: Model, mut manifest: Manifest) -> Result<Self, ModelError> {
        model.validate()?;
        manifest.architecture = model.arch.clone();
        manifest.normalization = model.norm.clone();
        manifest.schema_version = SCHEMA_VERSION;
        if manifest.residual_variance.len() != model.arch.state_dim {
            return Err(ModelError::Shape {
                what: "residual_variance",
                expected: model.arch.state_dim,
                got: manifest.residual_variance.len(),
            });
        }
        let id = digest(&encode_weights(&model)?, &manifest)?;
        manifest.model_id = id.to_string();
        Ok(Checkpoint { manifest, model, id })
    }

    /// The model id: SHA-256 over the weights and the manifest with its id empty.
    pub fn id(&self) -> &ModelId {
        &self.id
    }

    /// The two files' contents: (weights, manifest JSON).
    pub fn encode(&self) -> Result<(Vec<u8>, String), ModelError> {
        let weights = encode_weights(&self.model)?;
        let manifest = serde_json::to_string_pretty(&self.manifest).map_err(|e| ModelError::Checkpoint(e.to_string()))?;
        Ok((weights, manifest))
    }

    /// Rebuilds a checkpoint and verifies that the id matches its contents.
    pub fn decode(weights: &[u8], manifest_json: &str) -> Result<Self, ModelError> {
        let manifest: Manifest = serde_json::from_str(manifest_json).map_err(|e| ModelError::Checkpoint(format!("manifest: {e}")))?;
        if manifest.schema_version != SCHEMA_VERSION {
            return Err(ModelError::Checkpoint(format!(
                "manifest schema_version {} is not supported (this build reads {SCHEMA_VERSION})",
                manifest.schema_version
            )));
        }
        let stated = ModelId::try_from(manifest.model_id.clone()).map_err(|e| ModelError::Checkpoint(format!("manifest: {e}")))?;
        let model = decode_weights(&manifest.architecture, manifest.normalization.clone(), weights)?;
        let id = digest(weights, &manifest)?;
        if id != stated {
            return Err(ModelError::Checkpoint(format!(
                "model id mismatch: manifest says {stated}, contents hash to {id} (files modified or from different models)"
            )));
        }
        Ok(Checkpoint { manifest, model, id })
    }

    /// Writes `dir/weights.safetensors` and `dir/manifest.json`, each
    /// atomically; creates `dir` if needed.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        let io = |path: &Path| {
            let path = path.display().to_string();
            move |source| ModelError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let (weights, manifest) = self.encode()?;
        write_atomic(&dir.join(WEIGHTS_FILE), &weights).map_err(io(&dir.join(WEIGHTS_FILE)))?;
        write_atomic(&dir.join(MANIFEST_FILE), manifest.as_bytes()).map_err(io(&dir.join(MANIFEST_FILE)))
    }

    /// Reads `dir/weights.safetensors` and `dir/manifest.json` and checks them
    /// as [`Checkpoint::decode`] does.
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        let read = |name: &str| {
            let path: PathBuf = dir.join(name);
            std::fs::read(&path).map_err(|source| ModelError::Io { path: path.display().to_string(), source })
        };
        let weights = read(WEIGHTS_FILE)?;
        let manifest = String::from_utf8(read(MANIFEST_FILE)?).map_err(|_| ModelError::Checkpoint("manifest is not UTF-8".into()))?;
        Self::decode(&weights, &manifest)
    }
}

/// Writes `data` to `path` so that a reader sees the old file or the whole
/// new one, never a part: a temporary file beside it (named after the file
/// and this process, so two files of one folder, or two writers, never
/// share it), fsync, rename. The temporary file is removed on failure.
/// grip's one atomic write: checkpoints, and the reports and deploy files
/// of the `grip` tool.
pub fn write_atomic(path: &Path, data: &[u8]) -> std::io::Result<()> {
    let name = path.file_name().map_or_else(|| "file".into(), |n| n.to_string_lossy());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(data)?;
        f.sync_all()
    });
    let result = written.and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
