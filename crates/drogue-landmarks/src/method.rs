//! Any landmark detector a model folder can hold — a network, a cascaded CNN or an LBF
//! cascade — behind
//! one type, for the commands that only need predictions (evaluation, Tables II and III).

use std::path::Path;

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{BoundingBox, LandmarkScheme};
use drogue_nn::Result;

use crate::cascade::{Cascade, is_cascade_arch, load_cascade};
use crate::data::LabelledDrogue;
use crate::eval::{Evaluation, evaluate_predictions};
use crate::lbf::{Lbf, load_lbf};
use crate::model::{config_arch, load_model};
use crate::net::Network;
use crate::train::predict_all;

/// A trained landmark detector of any kind.
#[derive(Debug, Clone, PartialEq)]
pub enum LandmarkModel {
    /// A network (MPDCNN or a network baseline).
    Network(Network),
    /// An LBF cascade.
    Lbf(Lbf),
    /// A cascaded CNN.
    Cascade(Cascade),
}

impl LandmarkModel {
    /// Read a model folder of either kind (an LBF folder's `config.json` says
    /// `"arch": "lbf"`).
    ///
    /// ```
    /// use drogue_landmarks::{LandmarkModel, Lbf, LbfConfig};
    /// let dir = tempfile::tempdir().unwrap();
    /// drogue_landmarks::save_lbf(&Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap(), dir.path()).unwrap();
    /// assert_eq!(LandmarkModel::load(dir.path()).unwrap().name(), "lbf");
    /// ```
    pub fn load(dir: &Path) -> Result<Self> {
        // One read of the config picks the loader; each loader reads it in full.
        match config_arch(dir).as_deref() {
            Some("lbf") => load_lbf(dir).map(LandmarkModel::Lbf),
            Some(arch) if is_cascade_arch(arch) => load_cascade(dir).map(LandmarkModel::Cascade),
            _ => load_model(dir).map(LandmarkModel::Network),
        }
    }

    /// The method's name (`mpdcnn`, `sc1`, …, `lbf`).
    ///
    /// ```
    /// use drogue_landmarks::{LandmarkModel, Lbf, LbfConfig};
    /// let model = LandmarkModel::Lbf(Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap());
    /// assert_eq!(model.name(), "lbf");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            LandmarkModel::Network(n) => n.config().arch.name(),
            LandmarkModel::Lbf(_) => "lbf",
            LandmarkModel::Cascade(c) => c.config().arch.name(),
        }
    }

    /// The landmark scheme it was trained on.
    ///
    /// ```
    /// use drogue_landmarks::{LandmarkModel, Lbf, LbfConfig};
    /// let model = LandmarkModel::Lbf(Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap());
    /// assert_eq!(model.scheme(), drogue_geometry::LandmarkScheme::MajorAxis);
    /// ```
    pub fn scheme(&self) -> LandmarkScheme {
        match self {
            LandmarkModel::Network(n) => n.config().scheme,
            LandmarkModel::Lbf(l) => l.config().scheme,
            LandmarkModel::Cascade(c) => c.config().scheme,
        }
    }

    /// Whether it predicts the hub's and the rim's landmarks.
    ///
    /// ```
    /// use drogue_landmarks::{Arch, LandmarkModel, NetConfig, Network};
    /// let sc2 = LandmarkModel::Network(Network::new(NetConfig::preset(Arch::Sc2)).unwrap());
    /// assert_eq!(sc2.predicts(), [false, true]);
    /// ```
    pub fn predicts(&self) -> [bool; 2] {
        match self {
            LandmarkModel::Network(n) => {
                let a = n.config().arch;
                [a.predicts_inner(), a.predicts_outer()]
            }
            LandmarkModel::Lbf(_) | LandmarkModel::Cascade(_) => [true, true],
        }
    }

    /// The network, if it is one.
    ///
    /// ```
    /// use drogue_landmarks::{LandmarkModel, Lbf, LbfConfig};
    /// let model = LandmarkModel::Lbf(Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap());
    /// assert!(model.network().is_none());
    /// ```
    pub fn network(&self) -> Option<&Network> {
        match self {
            LandmarkModel::Network(n) => Some(n),
            LandmarkModel::Lbf(_) | LandmarkModel::Cascade(_) => None,
        }
    }

    /// Predicted landmarks (pixels of each drogue's image) for the annotated boxes.
    ///
    /// ```no_run
    /// # let drogues: Vec<drogue_landmarks::LabelledDrogue> = todo!();
    /// let model = drogue_landmarks::LandmarkModel::load("runs/lbf".as_ref()).unwrap();
    /// let predicted = model.predict_all(&drogues).unwrap();
    /// assert_eq!(predicted.len(), drogues.len());
    /// ```
    pub fn predict_all(
        &self,
        drogues: &[LabelledDrogue],
    ) -> Result<Vec<(Vec<Point2<f64>>, BoundingBox)>> {
        match self {
            LandmarkModel::Network(n) => predict_all(n, drogues),
            LandmarkModel::Lbf(l) => l.predict_all(drogues),
            LandmarkModel::Cascade(c) => c.predict_all(drogues),
        }
    }

    /// Evaluate it on `drogues` (their annotated boxes), as [`crate::evaluate`] does a
    /// network.
    ///
    /// ```no_run
    /// # let drogues: Vec<drogue_landmarks::LabelledDrogue> = todo!();
    /// let model = drogue_landmarks::LandmarkModel::load("models/mpdcnn".as_ref()).unwrap();
    /// println!("e = {:.2} %", 100.0 * model.evaluate(&drogues).unwrap().landmark_error);
    /// ```
    pub fn evaluate(&self, drogues: &[LabelledDrogue]) -> Result<Evaluation> {
        evaluate_predictions(
            self.name(),
            self.predicts(),
            &self.predict_all(drogues)?,
            drogues,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Arch, NetConfig};
    use crate::lbf::{LbfConfig, save_lbf};
    use crate::model::{CONFIG_FILE, save_model};

    #[test]
    fn a_folder_loads_as_the_kind_its_config_names() {
        let dir = tempfile::tempdir().unwrap();
        let net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
        save_model(&net, dir.path()).unwrap();
        let model = LandmarkModel::load(dir.path()).unwrap();
        assert_eq!(model.network(), Some(&net));
        assert_eq!((model.name(), model.predicts()), ("sc1", [true, false]));

        let lbf = Lbf::mean_only(LbfConfig::default(), vec![0.5; 96]).unwrap();
        save_lbf(&lbf, dir.path()).unwrap();
        let model = LandmarkModel::load(dir.path()).unwrap();
        assert_eq!(model, LandmarkModel::Lbf(lbf));
        assert_eq!((model.name(), model.predicts()), ("lbf", [true, true]));
        assert!(model.network().is_none());

        // An LBF config beside a network's weights: refused, naming the weights file.
        save_model(&net, dir.path()).unwrap();
        std::fs::write(
            dir.path().join(CONFIG_FILE),
            br#"{"arch": "lbf", "stages": 1}"#,
        )
        .unwrap();
        let e = LandmarkModel::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("model.safetensors"), "{e}");
    }
}
