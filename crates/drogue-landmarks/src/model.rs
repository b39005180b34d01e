//! Model folders: `config.json` (the [`NetConfig`]) beside `model.safetensors` (weights,
//! keyed by layer name), so the configuration saved with the weights rebuilds the network.
//! Training adds its checkpoint files (`drogue_landmarks::save_training`).

use std::collections::HashMap;
use std::path::Path;

use drogue_nn::{NnError, ParamSet, Result, load_weights, read_config, save_weights};

use crate::config::NetConfig;
use crate::net::Network;

/// The network configuration file of a model folder.
pub const CONFIG_FILE: &str = "config.json";

/// Write a model folder: `config.json` and `model.safetensors`, each atomically.
///
/// ```
/// use drogue_landmarks::{Arch, NetConfig, Network};
/// let dir = tempfile::tempdir().unwrap();
/// let net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
/// drogue_landmarks::save_model(&net, dir.path()).unwrap();
/// let back = drogue_landmarks::load_model(dir.path()).unwrap();
/// assert_eq!(back, net);
/// ```
pub fn save_model(network: &Network, dir: &Path) -> Result<()> {
    save_folder(
        network,
        network.config(),
        dir,
        network.config().arch.name(),
        "drogue-nn 1",
    )
}

/// Write any model folder: the weights of `params` (with `arch` and `format` in the
/// file's metadata) and `config` as `config.json`, each atomically.
pub(crate) fn save_folder<P: ParamSet, C: serde::Serialize>(
    params: &P,
    config: &C,
    dir: &Path,
    arch: &str,
    format: &str,
) -> Result<()> {
    let metadata = HashMap::from([
        ("arch".to_string(), arch.to_string()),
        ("format".to_string(), format.to_string()),
    ]);
    save_weights(params, dir, Some(metadata))?;
    drogue_data::write_json_atomic(&dir.join(CONFIG_FILE), config)?;
    Ok(())
}

/// The `arch` a model folder's `config.json` names, if it can be read: which kind of
/// model the folder holds.
pub(crate) fn config_arch(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join(CONFIG_FILE)).ok()?;
    let value: serde_json::Value = serde_json::from_str(&text).ok()?;
    value.get("arch")?.as_str().map(str::to_string)
}

/// Read only a model folder's configuration (`config.json`): the architecture, landmark
/// scheme and input size, without the weights.
///
/// ```
/// use drogue_landmarks::{Arch, NetConfig, Network};
/// let dir = tempfile::tempdir().unwrap();
/// let net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
/// drogue_landmarks::save_model(&net, dir.path()).unwrap();
/// assert_eq!(&drogue_landmarks::load_config(dir.path()).unwrap(), net.config());
/// ```
pub fn load_config(dir: &Path) -> Result<NetConfig> {
    read_config(&dir.join(CONFIG_FILE), "network")
}

/// Read a model folder written by [`save_model`] (or by training): the configuration
/// rebuilds the network, the weights fill it. Missing, truncated or corrupt files and
/// shapes that do not match the configuration are errors naming the file.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let e = drogue_landmarks::load_model(dir.path()).unwrap_err().to_string();
/// assert!(e.contains("config.json"));
/// ```
pub fn load_model(dir: &Path) -> Result<Network> {
    let config_path = dir.join(CONFIG_FILE);
    let config = load_config(dir)?;
    let mut network = Network::new(config).map_err(|e| NnError::Model {
        path: config_path,
        message: e.to_string(),
    })?;
    load_weights(&mut network, dir, CONFIG_FILE)?;
    Ok(network)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Arch;
    use drogue_nn::{WEIGHTS_FILE, to_safetensors};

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
        // Sizes that would allocate terabytes: refused before any allocation.
        for (field, value) in [("hidden", 1u64 << 40), ("input", 100_000)] {
            let mut huge = serde_json::to_value(NetConfig::preset(Arch::Mpdcnn)).unwrap();
            huge[field] = value.into();
            std::fs::write(dir.path().join(CONFIG_FILE), huge.to_string()).unwrap();
            let e = load_model(dir.path()).unwrap_err().to_string();
            assert!(e.contains("config.json") && e.contains(field), "{e}");
        }
        // An invalid config.
        std::fs::write(dir.path().join(CONFIG_FILE), b"{\"arch\": \"resnet\"}").unwrap();
        let e = load_model(dir.path()).unwrap_err().to_string();
        assert!(e.contains("config.json"), "{e}");
    }
}
