//! Safetensors files of a [`ParamSet`]: one writer and one loader for every model (f32
//! little-endian, keyed by the tensors' checkpoint names), and the JSON configuration read
//! beside them.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::error::{NnError, Result};
use crate::params::ParamSet;

/// The weights file of a model folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";

fn model_error(path: &Path, message: impl Into<String>) -> NnError {
    NnError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// `params` as safetensors bytes, with optional metadata.
///
/// ```
/// # use drogue_nn::{ParamSet, Tensor};
/// # #[derive(Clone)] struct W(Vec<f32>);
/// # impl ParamSet for W {
/// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
/// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
/// # }
/// let bytes = drogue_nn::to_safetensors(&W(vec![1.5, 2.5]), None).unwrap();
/// let mut back = W(vec![0.0; 2]);
/// drogue_nn::fill_from_safetensors(&mut back, &bytes, "w.safetensors".as_ref(), "config.json").unwrap();
/// assert_eq!(back.0, [1.5, 2.5]);
/// ```
pub fn to_safetensors<P: ParamSet + ?Sized>(
    params: &P,
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = params
        .tensors()
        .into_iter()
        .map(|t| {
            let data = t.values.iter().flat_map(|v| v.to_le_bytes()).collect();
            (t.name, data, t.shape)
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(name, data, shape)| {
            TensorView::new(Dtype::F32, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| NnError::Shape(format!("{name}: {e}")))
        })
        .collect::<Result<_>>()?;
    let bytes = safetensors::serialize(views, metadata)
        .map_err(|e| NnError::Shape(format!("serialising: {e}")))?;
    Ok(sorted_header(bytes))
}

/// The same safetensors bytes with the header's keys in sorted order: the crate writes
/// the metadata from a `HashMap`, whose order changes from process to process, and a
/// resumed run must write the same bytes as an uninterrupted one. The offsets do not
/// depend on the order, and the sorted header has the same length (the same keys and
/// values), padded as before.
fn sorted_header(mut bytes: Vec<u8>) -> Vec<u8> {
    let Some(len) = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .and_then(|n| usize::try_from(n).ok())
    else {
        return bytes;
    };
    let Some(header) = bytes.get(8..8 + len) else {
        return bytes;
    };
    // serde_json's maps are sorted (no `preserve_order`).
    let Ok(value) = serde_json::from_slice::<serde_json::Value>(header) else {
        return bytes;
    };
    let Ok(sorted) = serde_json::to_vec(&value) else {
        return bytes;
    };
    if sorted.len() <= len {
        let mut padded = sorted;
        padded.resize(len, b' ');
        bytes[8..8 + len].copy_from_slice(&padded);
    }
    bytes
}

/// Fill `params` from safetensors `bytes` read from `path`: every tensor present as F32,
/// of its shape, finite, and no others. `config_file` names the configuration the file
/// should match, for the message of a missing tensor.
///
/// ```
/// # use drogue_nn::{ParamSet, Tensor};
/// # #[derive(Clone)] struct W(Vec<f32>);
/// # impl ParamSet for W {
/// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
/// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
/// # }
/// let bytes = drogue_nn::to_safetensors(&W(vec![1.0; 3]), None).unwrap();
/// let e = drogue_nn::fill_from_safetensors(&mut W(vec![0.0; 2]), &bytes, "m.safetensors".as_ref(), "config.json");
/// assert!(e.unwrap_err().to_string().contains("shape [3], the config needs [2]"));
/// ```
pub fn fill_from_safetensors<P: ParamSet + ?Sized>(
    params: &mut P,
    bytes: &[u8],
    path: &Path,
    config_file: &str,
) -> Result<()> {
    let file = SafeTensors::deserialize(bytes)
        .map_err(|e| model_error(path, format!("not a valid safetensors file ({e})")))?;
    let expected: Vec<(String, Vec<usize>)> = params
        .tensors()
        .into_iter()
        .map(|t| (t.name, t.shape))
        .collect();
    for ((name, shape), values) in expected.iter().zip(params.tensors_mut()) {
        let tensor = file.tensor(name).map_err(|_| {
            model_error(
                path,
                format!("tensor `{name}` is missing (does the file match {config_file}?)"),
            )
        })?;
        if tensor.dtype() != Dtype::F32 {
            return Err(model_error(
                path,
                format!("tensor `{name}` is {:?}, expected F32", tensor.dtype()),
            ));
        }
        if tensor.shape() != shape.as_slice() {
            return Err(model_error(
                path,
                format!(
                    "tensor `{name}` has shape {:?}, the config needs {shape:?}",
                    tensor.shape()
                ),
            ));
        }
        for (v, chunk) in values.iter_mut().zip(tensor.data().chunks_exact(4)) {
            *v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(model_error(
                path,
                format!("tensor `{name}` has non-finite values"),
            ));
        }
    }
    if file.names().len() != expected.len() {
        return Err(model_error(
            path,
            format!(
                "{} tensors in the file, {config_file}'s model has {}",
                file.names().len(),
                expected.len()
            ),
        ));
    }
    Ok(())
}

/// Write `params` into `dir/model.safetensors` atomically (the folder made if needed).
///
/// ```
/// # use drogue_nn::{ParamSet, Tensor};
/// # #[derive(Clone)] struct W(Vec<f32>);
/// # impl ParamSet for W {
/// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
/// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
/// # }
/// let dir = tempfile::tempdir().unwrap();
/// drogue_nn::save_weights(&W(vec![2.0]), dir.path(), None).unwrap();
/// let mut back = W(vec![0.0]);
/// drogue_nn::load_weights(&mut back, dir.path(), "config.json").unwrap();
/// assert_eq!(back.0, [2.0]);
/// ```
pub fn save_weights<P: ParamSet + ?Sized>(
    params: &P,
    dir: &Path,
    metadata: Option<HashMap<String, String>>,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| NnError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    drogue_data::write_bytes_atomic(&dir.join(WEIGHTS_FILE), &to_safetensors(params, metadata)?)?;
    Ok(())
}

/// Fill `params` from `dir/model.safetensors` ([`fill_from_safetensors`]).
///
/// ```
/// # use drogue_nn::{ParamSet, Tensor};
/// # #[derive(Clone)] struct W(Vec<f32>);
/// # impl ParamSet for W {
/// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
/// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
/// # }
/// let dir = tempfile::tempdir().unwrap();
/// let e = drogue_nn::load_weights(&mut W(vec![0.0]), dir.path(), "config.json").unwrap_err();
/// assert!(e.to_string().contains("model.safetensors"));
/// ```
pub fn load_weights<P: ParamSet + ?Sized>(
    params: &mut P,
    dir: &Path,
    config_file: &str,
) -> Result<()> {
    load_tensors(params, &dir.join(WEIGHTS_FILE), config_file)
}

/// Fill `params` from the safetensors file `path`.
pub fn load_tensors<P: ParamSet + ?Sized>(
    params: &mut P,
    path: &Path,
    config_file: &str,
) -> Result<()> {
    let bytes = std::fs::read(path).map_err(|source| NnError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    fill_from_safetensors(params, &bytes, path, config_file)
}

/// A model folder's JSON configuration file, `what` naming the kind in the error.
///
/// ```
/// let e = drogue_nn::read_config::<u32>("no/such/config.json".as_ref(), "network").unwrap_err();
/// assert!(e.to_string().contains("no/such/config.json"));
/// ```
pub fn read_config<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| NnError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(text.strip_prefix('\u{feff}').unwrap_or(&text))
        .map_err(|e| model_error(path, format!("not a {what} configuration: {e}")))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::params::Tensor;

    #[derive(Clone)]
    struct W(Vec<f32>, Vec<f32>);

    impl ParamSet for W {
        fn tensors(&self) -> Vec<Tensor<'_>> {
            vec![
                Tensor {
                    name: "b".into(),
                    shape: vec![self.0.len()],
                    values: &self.0,
                },
                Tensor {
                    name: "a".into(),
                    shape: vec![self.1.len()],
                    values: &self.1,
                },
            ]
        }
        fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
            vec![&mut self.0, &mut self.1]
        }
    }

    #[test]
    fn the_same_weights_and_metadata_give_the_same_bytes() {
        let w = W(vec![1.0, 2.0, 3.0], vec![4.0]);
        let metadata = || {
            // Each map has its own hash keys: its order differs from map to map.
            Some(
                (0..12)
                    .map(|k| (format!("key{k}"), format!("value{k}")))
                    .collect::<HashMap<_, _>>(),
            )
        };
        let first = to_safetensors(&w, metadata()).unwrap();
        for _ in 0..20 {
            assert_eq!(to_safetensors(&w, metadata()).unwrap(), first);
        }
        let mut back = W(vec![0.0; 3], vec![0.0]);
        fill_from_safetensors(&mut back, &first, "w".as_ref(), "c").unwrap();
        assert_eq!((back.0, back.1), (vec![1.0, 2.0, 3.0], vec![4.0]));
    }
}
