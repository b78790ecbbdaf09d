//! The coil file of a stage calibration: the coils, the `[stage]` frames and the
//! calibrated `[workspace]`, the `[fit]` table, and the `[correction]` beyond the
//! model fitted on the calibration records solved with it.

use emtrack_core::calibration::{STAGE_FIT_PARAMS, STAGE_FIT_UNKNOWNS, stage_param};
use emtrack_core::nalgebra::Vector3;
use emtrack_core::solver::Workspace;
use emtrack_io::stage::{SignalKey, StageSection, insert_stage_section};

use super::StageCalibration;
use crate::coils::CoilFileError;
use crate::correction::Correction;
use crate::record::{Provenance, int};

/// The correction fitted for the file.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrectionOutcome {
    /// The calibration records solved (the correction's data).
    pub pairs: usize,
    /// The correction with the cross-validated RMS of every order tried,
    /// `[(order, position m, rotation rad)]`; `None` with too few solved records.
    #[allow(clippy::type_complexity)]
    pub fitted: Option<(Correction, Vec<(usize, Option<f64>, Option<f64>)>)>,
}

impl StageCalibration {
    /// The calibrated workspace: the box of the used records' positions plus
    /// `margin_m` (`None` if they span no volume).
    pub fn workspace(&self, margin_m: f64) -> Option<Workspace> {
        let positions: Vec<Vector3<f64>> = self
            .used
            .iter()
            .map(|&i| {
                self.fit
                    .frames
                    .pose(&self.records[i].obs.stage_from_mover)
                    .position_m
            })
            .collect();
        Workspace::around(positions, margin_m)
    }

    /// The correction beyond the model over `workspace`, from the used records solved
    /// with the fitted coils.
    pub fn fit_correction(&self, workspace: &Workspace) -> CorrectionOutcome {
        let fit = &self.fit;
        let mut tracker = emtrack_core::Tracker::new(*fit.model.gains(), Default::default())
            .with_model(fit.model)
            .with_workspace(*workspace);
        let mut pairs = Vec::new();
        for &i in &self.used {
            let obs = &self.records[i].obs;
            if let Ok(solved) = tracker.solve(&obs.s) {
                pairs.push((fit.frames.pose(&obs.stage_from_mover), solved.pose));
            }
        }
        CorrectionOutcome {
            pairs: pairs.len(),
            fitted: Correction::fit(workspace, &pairs),
        }
    }

    /// The coil file's text: with the `[workspace]` of `margin_m` and, when given, the
    /// `[correction]`. Checked to load as a coil file.
    pub fn coil_file_text(
        &self,
        provenance: &Provenance,
        signal: SignalKey,
        margin_m: f64,
        correction: Option<&Correction>,
    ) -> Result<String, CoilFileError> {
        let fit = &self.fit;
        let workspace = self.workspace(margin_m);
        let mut t = emtrack_io::coils_to_toml_table(&fit.model);
        provenance.insert(&mut t, "stage");
        t.insert("points".into(), int(fit.points));
        t.insert("unknowns".into(), int(STAGE_FIT_UNKNOWNS));
        t.insert("residual_rms".into(), fit.residual_rms.into());
        t.insert(
            "residual_unit".into(),
            "relative to each matrix's largest element".into(),
        );
        insert_stage_section(
            &mut t,
            &StageSection {
                frames: fit.frames,
                workspace,
            },
        );
        let mut f = toml::Table::new();
        f.insert("signal".into(), signal.key().into());
        f.insert("start".into(), self.start.into());
        f.insert("iterations".into(), int(fit.iterations));
        f.insert("sigma".into(), fit.sigma.into());
        f.insert("rcond".into(), fit.rcond.into());
        f.insert("excluded_records".into(), int(self.excluded.len()));
        f.insert(
            "std_err".into(),
            toml::Value::Array(fit.std_err.iter().map(|&v| v.into()).collect()),
        );
        f.insert(
            "std_err_order".into(),
            toml::Value::Array(
                (0..STAGE_FIT_PARAMS)
                    .map(|i| stage_param(i).to_string().into())
                    .collect(),
            ),
        );
        f.insert(
            "gauge".into(),
            "transmitter frame: origin at the transmitter x coil's centre, x along its axis, y axis in the plane of the x and y coils' axes; sensor frame likewise from the receiver coils".into(),
        );
        if workspace.is_some() {
            f.insert("workspace_margin_m".into(), margin_m.into());
        }
        t.insert("fit".into(), toml::Value::Table(f));
        if let Some(c) = correction {
            t.insert("correction".into(), toml::Value::Table(c.to_toml()));
        }
        let text = format!(
            "# Coil characterization and stage frames: emtrack calibrate stage (docs/design.md).\n{}",
            toml::to_string(&t).map_err(|e| CoilFileError::Serialize(e.to_string()))?
        );
        emtrack_io::coils_from_toml_str(&text, "output")
            .map_err(|e| CoilFileError::DoesNotLoad(e.to_string()))?;
        Ok(text)
    }
}
