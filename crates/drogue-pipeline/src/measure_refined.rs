//! Measuring the drogue in a box a finder refined ([`crate::Finder::refine_box`]): the
//! pipeline's measurement with the no-drogue check, and a washed-out canopy's lone hub
//! taken for the hub with the rim drawn from it.

use drogue_geometry::BoundingBox;
use drogue_landmarks::Workspace;
use image::GrayImage;

use crate::{
    Evidence, FrameMeasurement, Pipeline, PipelineError, Result, WashedCanopy, rim_from_hub,
    washed_out_hub,
};

impl Pipeline {
    /// Measure the drogue in a refined box ([`crate::Finder::refine_box`]); with `washed`, the
    /// box (and, when the no-drogue check rejects it, its middle) is tried as the hub of a
    /// washed-out canopy ([`crate::Refinement::washed_canopy`]), and the box measured is then the
    /// rim drawn from the hub, with a note saying so. Gives the box measured and the
    /// measurement.
    ///
    /// ```no_run
    /// # let (p, frame, refined): (drogue_pipeline::Pipeline, image::GrayImage, drogue_geometry::BoundingBox) = todo!();
    /// let washed = drogue_pipeline::WashedCanopy::default();
    /// let (b, m) = p.measure_refined(&frame, &refined, Some(&washed), &mut Default::default()).unwrap();
    /// println!("{b:?}: {:?} m", m.measurement.position);
    /// ```
    pub fn measure_refined(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        washed: Option<&WashedCanopy>,
        workspace: &mut Workspace,
    ) -> Result<(BoundingBox, FrameMeasurement)> {
        self.measure_refined_with(image, bbox, washed, Evidence::Full, workspace)
    }

    /// [`Pipeline::measure_refined`] with the check's image evidence as `evidence` says.
    pub(crate) fn measure_refined_with(
        &self,
        image: &GrayImage,
        bbox: &BoundingBox,
        washed: Option<&WashedCanopy>,
        evidence: Evidence,
        workspace: &mut Workspace,
    ) -> Result<(BoundingBox, FrameMeasurement)> {
        // A lone hub on clipped white can pass the check as a small whole drogue (its
        // edge taken for the rim's): look for one first.
        if let Some(m) = washed
            .and_then(|w| washed_out_hub(image, bbox, w))
            .and_then(|hub| self.measure_from_hub(image, &hub, workspace))
        {
            return Ok(m);
        }
        let why = match self.measure_checking(image, bbox, workspace, evidence) {
            Err(PipelineError::NoDrogue(why)) => why,
            other => return other.map(|m| (*bbox, m)),
        };
        // A box already the size of the rim (a track's, from a hub before): its hub.
        washed
            .and_then(|w| self.measure_hub_in(image, bbox, w, workspace))
            .ok_or(PipelineError::NoDrogue(why))
    }

    /// The measurement of a washed-out canopy whose rim would be `rim_box` (a track's
    /// prediction): the hub looked for in the box's middle, its size the rim's scaled by
    /// the drogue's radii, and the rim drawn from it ([`Pipeline::measure_refined`]).
    /// `None` when there is no such hub there.
    pub(crate) fn measure_hub_in(
        &self,
        image: &GrayImage,
        rim_box: &BoundingBox,
        washed: &WashedCanopy,
        workspace: &mut Workspace,
    ) -> Option<(BoundingBox, FrameMeasurement)> {
        let ratio = self.geometry.outer_radius() / self.geometry.inner_radius();
        let c = rim_box.centre();
        let (w, h) = (rim_box.width / ratio, rim_box.height / ratio);
        let inner = BoundingBox::centred(c, w, h).ok()?;
        let hub = washed_out_hub(image, &inner, washed)?;
        self.measure_from_hub(image, &hub, workspace)
    }

    /// The measurement in the box of the rim drawn from a washed-out canopy's `hub`
    /// (without the check's rim edge, which such a rim does not show), with a note.
    fn measure_from_hub(
        &self,
        image: &GrayImage,
        hub: &drogue_geometry::Ellipse,
        workspace: &mut Workspace,
    ) -> Option<(BoundingBox, FrameMeasurement)> {
        let rim = rim_from_hub(&self.camera, &self.geometry, hub).ok()?;
        let rim_box = BoundingBox::around_ellipse(&rim);
        let mut m = self
            .measure_checking(image, &rim_box, workspace, Evidence::NoRimEdge)
            .ok()?;
        m.notes.push(format!(
            "the canopy is washed out (clipped white around a hub of {:.1} px): the rim is drawn from the hub",
            hub.semi_major()
        ));
        m.washed_hub = Some(*hub);
        // The rim is drawn, not seen: the joint fit would fit the hub to a guess.
        if m.joint.take().is_some() {
            m.notes.push(
                "the rim is drawn from the hub: the position is eq. 11's, not the joint fit's"
                    .into(),
            );
        }
        m.headline = drogue_geometry::Headline::eq11(&m.measurement);
        Some((rim_box, m))
    }
}
