//! Model folders: `config.json` (the [`NetConfig`]) beside `model.safetensors` (weights,
//! keyed by layer name), so the configuration saved with the weights rebuilds the network.
//! Training adds `optimizer.safetensors` (Adam's moments) and `state.json`.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::error::{NnError, Result};
use crate::net::{NetConfig, Network};

/// The weights file of a model folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The network configuration file of a model folder.
pub const CONFIG_FILE: &str = "config.json";

fn model_error(path: &Path, message: impl Into<String>) -> NnError {
    NnError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Serialise a network's tensors (safetensors, f32 little-endian).
pub(crate) fn to_safetensors(
    network: &Network,
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>> {
    serialize_tensors(network.parameters(), network.parameter_shapes(), metadata)
}

/// Serialise named f32 tensors of the given shapes (safetensors, little-endian).
pub(crate) fn serialize_tensors(
    tensors: Vec<(String, &[f32])>,
    shapes: Vec<Vec<usize>>,
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .into_iter()
        .zip(shapes)
        .map(|((name, values), shape)| {
            (
                name,
                values.iter().flat_map(|v| v.to_le_bytes()).collect(),
                shape,
            )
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
    safetensors::serialize(views, metadata).map_err(|e| NnError::Shape(format!("serialising: {e}")))
}

/// Fill `network`'s tensors from safetensors bytes; every tensor must be present with the
/// right shape and type.
pub(crate) fn from_safetensors(network: &mut Network, bytes: &[u8], path: &Path) -> Result<()> {
    let file = SafeTensors::deserialize(bytes)
        .map_err(|e| model_error(path, format!("not a valid safetensors file ({e})")))?;
    let shapes = network.parameter_shapes();
    let mut k = 0;
    let mut failure: Option<NnError> = None;
    network.visit_mut(|name, values| {
        if failure.is_some() {
            return;
        }
        let expected = &shapes[k];
        k += 1;
        let tensor = match file.tensor(name) {
            Ok(t) => t,
            Err(_) => {
                failure = Some(model_error(
                    path,
                    format!("tensor `{name}` is missing (does the file match config.json?)"),
                ));
                return;
            }
        };
        if tensor.dtype() != Dtype::F32 {
            failure = Some(model_error(
                path,
                format!("tensor `{name}` is {:?}, expected F32", tensor.dtype()),
            ));
            return;
        }
        if tensor.shape() != expected.as_slice() {
            failure = Some(model_error(
                path,
                format!(
                    "tensor `{name}` has shape {:?}, the config needs {expected:?}",
                    tensor.shape()
                ),
            ));
            return;
        }
        for (v, chunk) in values.iter_mut().zip(tensor.data().chunks_exact(4)) {
            *v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        }
        if values.iter().any(|v| !v.is_finite()) {
            failure = Some(model_error(
                path,
                format!("tensor `{name}` has non-finite values"),
            ));
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let expected = network.parameters().len();
    if file.names().len() != expected {
        return Err(model_error(
            path,
            format!(
                "{} tensors in the file, the config's network has {expected}",
                file.names().len()
            ),
        ));
    }
    Ok(())
}

/// Write a model folder: `config.json` and `model.safetensors`, each atomically.
///
/// ```
/// use drogue_nn::{Arch, NetConfig, Network};
/// let dir = tempfile::tempdir().unwrap();
/// let net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
/// drogue_nn::save_model(&net, dir.path()).unwrap();
/// let back = drogue_nn::load_model(dir.path()).unwrap();
/// assert_eq!(back, net);
/// ```
pub fn save_model(network: &Network, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| NnError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let metadata = HashMap::from([
        ("arch".to_string(), network.config().arch.name().to_string()),
        ("format".to_string(), "drogue-nn 1".to_string()),
    ]);
    drogue_data::write_bytes_atomic(
        &dir.join(WEIGHTS_FILE),
        &to_safetensors(network, Some(metadata))?,
    )?;
    drogue_data::write_json_atomic(&dir.join(CONFIG_FILE), network.config())?;
    Ok(())
}

/// Read only a model folder's configuration (`config.json`): the architecture, landmark
/// scheme and input size, without the weights.
///
/// ```
/// use drogue_nn::{Arch, NetConfig, Network};
/// let dir = tempfile::tempdir().unwrap();
/// let net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
/// drogue_nn::save_model(&net, dir.path()).unwrap();
/// assert_eq!(&drogue_nn::load_config(dir.path()).unwrap(), net.config());
/// ```
pub fn load_config(dir: &Path) -> Result<NetConfig> {
    read_config(&dir.join(CONFIG_FILE), "network")
}

/// A model folder's JSON configuration file, `what` naming the kind in the error.
pub(crate) fn read_config<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| NnError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text)
        .map_err(|e| model_error(path, format!("not a {what} configuration: {e}")))
}

/// Read a model folder written by [`save_model`] (or by training): the configuration
/// rebuilds the network, the weights fill it. Missing, truncated or corrupt files and
/// shapes that do not match the configuration are errors naming the file.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let e = drogue_nn::load_model(dir.path()).unwrap_err().to_string();
/// assert!(e.contains("config.json"));
/// ```
pub fn load_model(dir: &Path) -> Result<Network> {
    let config_path = dir.join(CONFIG_FILE);
    let config = load_config(dir)?;
    let mut network = Network::new(config).map_err(|e| model_error(&config_path, e.to_string()))?;
    let weights_path = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&weights_path).map_err(|source| NnError::Io {
        path: weights_path.clone(),
        source,
    })?;
    from_safetensors(&mut network, &bytes, &weights_path)?;
    Ok(network)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::Arch;

    #[test]
    fn broken_model_files_are_explained() {
        let dir = tempfile::tempdir().unwrap();
        let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
        save_model(&net, dir.path()).unwrap();
        let weights = dir.path().join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).unwrap();
        // Truncated.
        std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
        let e = load_model(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("model.safetensors") && e.contains("not a valid safetensors"),
            "{e}"
        );
        // Garbage.
        std::fs::write(&weights, b"hello").unwrap();
        assert!(load_model(dir.path()).is_err());
        // Weights of another architecture than the config says.
        std::fs::write(&weights, &bytes).unwrap();
        let other = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
        std::fs::write(&weights, to_safetensors(&other, None).unwrap()).unwrap();
        let e = load_model(dir.path()).unwrap_err().to_string();
        assert!(e.contains("missing") || e.contains("shape"), "{e}");
        // A config whose sizes differ from the weights'.
        std::fs::write(&weights, &bytes).unwrap();
        let mut config = NetConfig::preset(Arch::Mpdcnn);
        config.hidden = 100;
        drogue_data::write_json_atomic(&dir.path().join(CONFIG_FILE), &config).unwrap();
        let e = load_model(dir.path()).unwrap_err().to_string();
        assert!(e.contains("shape") && e.contains("fc1"), "{e}");
        // An invalid config.
        std::fs::write(dir.path().join(CONFIG_FILE), b"{\"arch\": \"resnet\"}").unwrap();
        let e = load_model(dir.path()).unwrap_err().to_string();
        assert!(e.contains("config.json"), "{e}");
    }
}
