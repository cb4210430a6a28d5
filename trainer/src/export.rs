//! Writing and checking model files exactly as docs/model-format.md says: only the tensors of
//! `tensor_specs(cfg)`, all F32, and `__metadata__` = { CONFIG_KEY: ModelConfig::to_json() }.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context};
use candle_core::{DType, Tensor};
use candle_nn::VarMap;
use mmvae_runtime::{tensor_specs, ModelConfig, CONFIG_KEY};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

/// Serialise named F32 tensors with `metadata` to `path` atomically (write, then rename).
pub fn write_tensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
) -> anyhow::Result<()> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(name, t)| {
            let v = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
            Ok((
                name.clone(),
                t.dims().to_vec(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    let views = bytes
        .iter()
        .map(|(n, shape, b)| Ok((n.as_str(), TensorView::new(Dtype::F32, shape.clone(), b)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let data = safetensors::serialize(views, Some(metadata))?;
    mmvae_sim::atomic::write_atomic(path, &data)
        .with_context(|| format!("writing {}", path.display()))
}

/// The model's variables in `tensor_specs(cfg)` order, each checked for presence and shape.
pub fn model_tensors(varmap: &VarMap, cfg: &ModelConfig) -> anyhow::Result<Vec<(String, Tensor)>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| anyhow::anyhow!("VarMap lock poisoned"))?;
    let specs = tensor_specs(cfg);
    if let Some(extra) = data.keys().find(|k| !specs.iter().any(|s| &s.name == *k)) {
        bail!("variable `{extra}` is not part of the model format");
    }
    specs
        .iter()
        .map(|s| {
            let v = data
                .get(&s.name)
                .with_context(|| format!("variable `{}` is missing", s.name))?;
            if v.dims() != s.shape.as_slice() {
                bail!(
                    "variable `{}` is {:?}, the format says {:?}",
                    s.name,
                    v.dims(),
                    s.shape
                );
            }
            Ok((s.name.clone(), v.as_tensor().clone()))
        })
        .collect()
}

/// Write the model file for `cfg` from the variables of `varmap`.
pub fn export(varmap: &VarMap, cfg: &ModelConfig, path: &Path) -> anyhow::Result<()> {
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("model config: {e}"))?;
    let tensors = model_tensors(varmap, cfg)?;
    let meta = HashMap::from([(CONFIG_KEY.to_string(), cfg.to_json())]);
    write_tensors(path, &tensors, meta)
}

/// Check a model file's bytes against the format; returns its config.
pub fn check_model_file(bytes: &[u8]) -> anyhow::Result<ModelConfig> {
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let json = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(CONFIG_KEY))
        .with_context(|| format!("no `{CONFIG_KEY}` in __metadata__"))?;
    let cfg = ModelConfig::from_json(json).map_err(|e| anyhow::anyhow!("{CONFIG_KEY}: {e}"))?;
    let st = SafeTensors::deserialize(bytes)?;
    let specs = tensor_specs(&cfg);
    if let Some(extra) = st
        .names()
        .into_iter()
        .find(|n| !specs.iter().any(|s| s.name == *n))
    {
        bail!("tensor `{extra}` is not part of the model format");
    }
    for s in &specs {
        let v = st
            .tensor(&s.name)
            .with_context(|| format!("tensor `{}` is missing", s.name))?;
        if v.dtype() != Dtype::F32 || v.shape() != s.shape.as_slice() {
            bail!(
                "tensor `{}` is {:?} {:?}, expected F32 {:?}",
                s.name,
                v.dtype(),
                v.shape(),
                s.shape
            );
        }
    }
    Ok(cfg)
}
