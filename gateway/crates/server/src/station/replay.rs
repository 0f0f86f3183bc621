//! A replay station: the recorded session's input, and its tick-by-tick check against the recording.

use super::*;

/// What a replay plays: the recorded session, its parameters and its device input.
pub(super) struct Replaying {
    pub(super) setup: crate::recording::Setup,
    pub(super) params: Arc<Params>,
    pub(super) frames: Vec<tuohy_haptics::replay::ReplayFrame>,
    /// Every recorded tick's model force, gauge pressure and depth, as recorded, to compare the
    /// replay against.
    pub(super) expected: Vec<Expected>,
    /// Whether the recording holds the physical syringe's state.
    pub(super) syringe_recorded: bool,
    /// The recorded commands.
    pub(super) commands: Vec<crate::recording::CommandRecord>,
}

/// What a replayed tick must reproduce.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
pub(super) struct Expected {
    pub(super) model_force_n: [f64; 3],
    pub(super) pressure_kpa: Option<f64>,
    pub(super) depth_mm: f64,
    /// The physical syringe, while fitted (absent from recordings made before it).
    #[serde(default)]
    pub(super) syringe: Option<proto::SyringeState>,
}

/// A replay's progress and its agreement with the recording, tick by tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct ReplayStatus {
    /// The recording's session.
    pub session: u32,
    /// Ticks the recording holds.
    pub recorded_ticks: u64,
    /// Ticks replayed so far.
    pub replayed_ticks: u64,
    /// Replayed ticks whose model force, gauge pressure or depth differs from the recorded one
    /// (0 unless the model or its parameters changed since the recording).
    pub mismatched_ticks: u64,
    /// The first of them, if any.
    pub first_mismatch: Option<u64>,
}

/// The replay's check, shared with the pump.
pub(super) struct ReplayCheck {
    pub(super) session: u32,
    pub(super) expected: Vec<Expected>,
    /// Whether the recording holds the physical syringe's state (made since it was added).
    pub(super) syringe_recorded: bool,
    pub(super) replayed: std::sync::atomic::AtomicU64,
    pub(super) mismatched: std::sync::atomic::AtomicU64,
    pub(super) first_mismatch: std::sync::atomic::AtomicU64,
}

impl ReplayCheck {
    /// Compares the next replayed sample with the recorded one (the pump, in order).
    pub(super) fn check(&self, s: &Sample) {
        let i = self.replayed.fetch_add(1, Ordering::Relaxed);
        let f = s.model.force_n;
        let got = Expected {
            model_force_n: [f.x, f.y, f.z].map(|v| round_to(v, FORCE_STEP_N)),
            pressure_kpa: s
                .plunger_pressed
                .then(|| round_to(s.model.pressure_kpa, PRESSURE_STEP_KPA)),
            depth_mm: round_to(s.model.depth_mm, LENGTH_STEP_MM),
            // A recording made before the physical syringe has none to agree with.
            syringe: syringe_state(s).filter(|_| self.syringe_recorded),
        };
        if usize::try_from(i).ok().and_then(|i| self.expected.get(i)) != Some(&got) {
            self.mismatched.fetch_add(1, Ordering::Relaxed);
            let _first = self.first_mismatch.compare_exchange(
                u64::MAX,
                i,
                Ordering::Relaxed,
                Ordering::Relaxed,
            );
        }
    }

    pub(super) fn status(&self) -> ReplayStatus {
        let first = self.first_mismatch.load(Ordering::Relaxed);
        ReplayStatus {
            session: self.session,
            recorded_ticks: self.expected.len() as u64,
            replayed_ticks: self.replayed.load(Ordering::Relaxed),
            mismatched_ticks: self.mismatched.load(Ordering::Relaxed),
            first_mismatch: (first != u64::MAX).then_some(first),
        }
    }
}

impl Replaying {
    pub(super) fn load(path: &std::path::Path) -> Result<Self, ReplayError> {
        let rec = crate::recording::read(path)?;
        if rec.inputs.is_empty() {
            return Err(ReplayError::NoInput {
                path: path.to_owned(),
            });
        }
        if !rec.finished {
            tracing::warn!(path = %path.display(), ticks = rec.inputs.len(), "the recording was not finished (a crashed session): replaying what it holds");
        }
        let params = Params::from_files(&rec.setup.parameter_files).map_err(|source| {
            ReplayError::Params {
                path: path.to_owned(),
                source,
            }
        })?;
        let mut expected = Vec::with_capacity(rec.samples.len());
        for (index, data) in rec.samples.iter().enumerate() {
            let f: Expected =
                serde_json::from_slice(&data.json).map_err(|source| ReplayError::Sample {
                    path: path.to_owned(),
                    index,
                    source,
                })?;
            expected.push(f);
        }
        let ticks = rec.inputs.len().min(expected.len());
        expected.truncate(ticks);
        let syringe_recorded = rec.setup.records_syringe;
        let frames = rec.inputs[..ticks]
            .iter()
            .map(crate::recording::DeviceInput::frame)
            .collect();
        Ok(Self {
            setup: rec.setup,
            params: Arc::new(params),
            frames,
            expected,
            syringe_recorded,
            commands: rec.commands,
        })
    }

    /// The recorded device's facts (the limits the session ran with).
    pub(super) fn facts(&self) -> DeviceFacts {
        facts_of(&self.setup.device)
    }

    /// The session's model, built as the session built it.
    pub(super) fn model(&self, stiffness: f64) -> Result<Model, ReplayError> {
        let s = &self.setup.session;
        let patient = patient_of(&s.patient.patient)?;
        let needle = Needle::from_gauge(
            &self.params.needles,
            tip_type(s.options.tip),
            &s.options.gauge,
        )?;
        let seed = s.options.seed.ok_or(ReplayError::NoSeed)?;
        model_for(
            &self.params,
            &patient,
            needle,
            u64::from(seed),
            s.options.false_lor,
            stiffness,
            s.options.spine_flexion,
        )
        .map_err(|e| ReplayError::Model(e.message))
    }
}

/// A replay's attempt: the recorded session's trainer, fed the recorded commands at their
/// recorded points. Sent before the loop starts, so that the trainer sees the first tick.
pub(super) fn start_replay_attempt(
    r: &Replaying,
    catalogue: &tuohy_trainer::Catalogue,
    patient_from_device: UnitQuaternion<f64>,
    tx: &mpsc::Sender<PumpMsg>,
) -> Result<(), ReplayError> {
    let s = &r.setup.session;
    let Ok(mode) = parse_mode(&s.mode) else {
        return Ok(()); // a mode the trainer does not know: replay the loop alone
    };
    let stack = ScaledStack::for_patient(&r.params.stack, &patient_of(&s.patient.patient)?);
    let spine = r.params.session_spine(
        &stack,
        s.options.spine_flexion,
        u64::from(s.options.seed.unwrap_or(0)),
    )?;
    let trainer = tuohy_trainer::Trainer::new(
        trainer_config(mode, &s.patient.patient, &s.options, patient_from_device),
        catalogue,
        &stack,
        spine.as_ref(),
    )?;
    let path = spine.as_ref().map(|spine| {
        let names = tuohy_model::soft::tissue_names(&r.params.stack);
        Box::new(TissuePathCaster::new(spine, names, stack_bottom_mm(&stack)))
    });
    let _sent = tx
        .send(PumpMsg::Start {
            trainer: Box::new(trainer),
            session: s.id,
            generation: 0,
            path,
        })
        .is_ok();
    for record in &r.commands {
        if let Some(command) = trainer_command(&record.command) {
            let _sent = tx
                .send(PumpMsg::Command {
                    command,
                    record: record.clone(),
                    at_ns: Some(record.time.as_ns()),
                })
                .is_ok();
        }
    }
    Ok(())
}
