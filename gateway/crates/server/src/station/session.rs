//! A session: its patient and model, its start and end, and the controller's commands.

use super::*;

/// How many of a session's events are kept for a late client's snapshot.
pub(super) const SNAPSHOT_EVENTS: usize = 500;

/// The session in progress and its events.
#[derive(Debug, Default)]
pub(super) struct Sessions {
    pub(super) current: Option<proto::SessionView>,
    pub(super) events: VecDeque<proto::Event>,
}

/// The plausible range of a patient's body-mass index, kg/m^2. Each measure within its own
/// range can still make an impossible body (30 kg at 2.2 m is a BMI of 6, 250 kg at 1.2 m one
/// of 174, with a skin-to-epidural distance beyond the device's reach).
pub const BMI_RANGE: std::ops::RangeInclusive<f64> = 15.0..=60.0;

/// A patient from the client's or the configuration's measures: each within the model's range,
/// and their BMI within [`BMI_RANGE`]; else a sentence.
pub fn plausible_patient(weight_kg: f64, height_m: f64, age_years: f64) -> Result<Patient, String> {
    let p = Patient::new(weight_kg, height_m, age_years).map_err(|e| e.to_string())?;
    let bmi = p.bmi();
    if !BMI_RANGE.contains(&bmi) {
        return Err(format!(
            "a BMI of {bmi:.1} ({weight_kg} kg at {height_m} m) is outside the plausible range {}-{} kg/m^2",
            BMI_RANGE.start(),
            BMI_RANGE.end()
        ));
    }
    Ok(p)
}

/// The trainer's mode from a session's `mode`.
pub(super) fn parse_mode(mode: &str) -> Result<tuohy_trainer::Mode, Refusal> {
    serde_json::from_value(serde_json::Value::String(mode.to_owned())).map_err(|_| {
        Refusal::bad(format!(
            "mode `{mode}` is not one of tutorial, local_anaesthesia, needle_insertion, full_procedure"
        ))
    })
}

pub(super) fn patient_of(
    p: &proto::PatientSpec,
) -> Result<Patient, tuohy_model::patient::PatientError> {
    Patient::new(p.weight_kg, p.height_m, p.age_years)
}

/// The trainer's set-up from a session's patient and options.
pub(super) fn trainer_config(
    mode: tuohy_trainer::Mode,
    patient: &proto::PatientSpec,
    o: &proto::SessionOptions,
    patient_from_device: UnitQuaternion<f64>,
) -> tuohy_trainer::TrainerConfig {
    tuohy_trainer::TrainerConfig {
        mode,
        difficulty: tuohy_trainer::Difficulty {
            // The patient itself is the session's; the preset names it if it is one.
            patient: tuohy_trainer::PatientPreset::of(
                patient.weight_kg,
                patient.height_m,
                patient.age_years,
            ),
            spine_flexion: o.spine_flexion,
            interspace: o.interspace,
            approach: o.approach,
            sex: o.sex,
            aids: o.aids,
            false_lor: o.false_lor,
            blood_probability: o.blood_probability,
        },
        seed: u64::from(o.seed.unwrap_or(0)),
        patient_from_device,
    }
}

/// The trainer's part of a client's message, if it has one.
pub(super) fn trainer_command(m: &proto::ClientMessage) -> Option<tuohy_trainer::Command> {
    use proto::ClientMessage as M;
    use tuohy_trainer::Command as C;
    Some(match *m {
        M::SetTool { tool } => C::SetTool { tool },
        M::SetSyringe { fitted, .. } => C::SetSyringe { fitted },
        M::SetPlunger { pressed, .. } => C::SetPlunger { pressed },
        M::Mark {} => C::Mark,
        M::RotateBevel { deg } => C::RotateBevel { deg },
        M::AdvanceCatheter { mm } => C::AdvanceCatheter { mm },
        M::WithdrawCatheter { mm } => C::WithdrawCatheter { mm },
        M::RemoveNeedle {} => C::RemoveNeedle,
        M::FixCatheter {} => C::FixCatheter,
        _ => return None,
    })
}

/// The bottom of a patient's scaled stack, mm.
pub(super) fn stack_bottom_mm(stack: &ScaledStack) -> f64 {
    stack.layers.last().map_or(0.0, |l| l.bottom_mm())
}

pub(super) fn tip_type(t: proto::Tip) -> TipType {
    match t {
        proto::Tip::Beveled => TipType::Beveled,
        proto::Tip::Coned => TipType::Coned,
        proto::Tip::Triangular => TipType::Triangular,
    }
}

pub(super) fn model_for(
    params: &Params,
    patient: &Patient,
    needle: Needle,
    seed: u64,
    false_lor: bool,
    stiffness: f64,
    spine_flexion: f64,
) -> Result<Model, Refusal> {
    let stack = ScaledStack::for_patient(&params.stack, patient);
    let spine = params
        .session_spine(&stack, spine_flexion, seed)
        .map_err(|e| Refusal::bad(e.to_string()))?;
    let config = ModelConfig {
        needle,
        influences: Influences::default(),
        terms: Terms::ALL,
        seed,
        false_lor,
        max_stable_stiffness_n_per_mm: stiffness,
    };
    let model = Model::training(params, stack, config).map_err(|e| Refusal::bad(e.to_string()))?;
    Ok(match spine {
        Some(spine) => model.with_spine(spine),
        None => model,
    })
}

/// The model's view of a patient, for the wire.
pub fn patient_view(params: &Params, patient: &Patient) -> proto::PatientView {
    let stack = ScaledStack::for_patient(&params.stack, patient);
    proto::PatientView {
        patient: proto::PatientSpec {
            weight_kg: patient.weight_kg(),
            height_m: patient.height_m(),
            age_years: patient.age_years(),
        },
        scale_factor: stack.scale_factor,
        bmi: patient.bmi(),
        layers: stack
            .layers
            .iter()
            .map(|l| proto::LayerMsg {
                name: l.name.clone(),
                top_mm: l.top_mm,
                thickness_mm: l.thickness_mm,
            })
            .collect(),
        dse_mm: stack.dse_mm(),
    }
}

impl Station {
    /// Applies a controller's message (other than hello) from connection `client`, and
    /// records it in the session's recording, refused or not.
    pub(super) fn control(
        &mut self,
        client: u64,
        message: proto::ClientMessage,
    ) -> Result<(), Refusal> {
        let started = matches!(message, proto::ClientMessage::StartSession { .. });
        let record = crate::recording::CommandRecord {
            time: proto::Time::from_ns(tuohy_haptics::rt::monotonic_ns()),
            client,
            command: message.clone(),
            refused: None,
        };
        // A session's end is its recording's last command, its start its first; anything else
        // goes to the recording in progress.
        if matches!(message, proto::ClientMessage::EndSession {}) {
            self.record(RecMsg::Command(record.clone()));
        }
        let trainer = trainer_command(&message);
        let result = self.apply(message);
        if let (Some(command), Ok(())) = (trainer, &result) {
            // The trainer's commands are recorded where the pump's trainer applies them.
            let _gone = self
                .to_pump
                .send(PumpMsg::Command {
                    command,
                    record,
                    at_ns: None,
                })
                .is_err();
            return result;
        }
        let ended = matches!(record.command, proto::ClientMessage::EndSession {});
        if !ended && (!started || result.is_ok()) {
            let refused = result
                .as_ref()
                .err()
                .map(|r| format!("{}: {}", r.code, r.message));
            self.record(RecMsg::Command(crate::recording::CommandRecord {
                refused,
                ..record
            }));
        }
        result
    }

    /// Ok(true) if a session is running (the trainer's commands need one).
    /// Whether a scored (not practice) attempt is running: its settings are fixed until it ends.
    fn scored_attempt_running(&self) -> bool {
        self.sessions
            .current
            .as_ref()
            .is_some_and(|v| v.outcome == proto::Outcome::Running && !v.options.practice)
    }

    pub(super) fn attempt_running(&self) -> Result<bool, Refusal> {
        let running = self
            .sessions
            .current
            .as_ref()
            .is_some_and(|v| v.outcome == proto::Outcome::Running);
        if running {
            Ok(true)
        } else {
            Err(Refusal {
                code: "no_session",
                message: "no session is running: start one first".into(),
            })
        }
    }

    pub(super) fn apply(&mut self, message: proto::ClientMessage) -> Result<(), Refusal> {
        use proto::ClientMessage as M;
        if let Some(r) = &self.shared.replaying {
            return Err(Refusal {
                code: "replay",
                message: format!(
                    "this station is replaying session {} of {}: it takes no commands",
                    r.id, r.trainee
                ),
            });
        }
        let sent = match message {
            M::Hello { .. } => return Err(Refusal::bad("hello is only the first message")),
            M::StartSession {
                trainee,
                patient,
                mode,
                options,
            } => return self.start_session(trainee, patient, mode, options),
            M::EndSession {} => {
                if !self.finish_session(proto::Outcome::Ended) {
                    return Err(Refusal {
                        code: "no_session",
                        message: "no session is running".into(),
                    });
                }
                true
            }
            M::SetTool { tool } => {
                self.shared.tool.store(tool_code(tool), Ordering::Relaxed);
                // The finger and the swab feel the back's surface; the needles, the model.
                self.command(Command::SetPalpation(matches!(
                    tool,
                    proto::Tool::Palpation | proto::Tool::Swab
                )))
            }
            M::Mark {} | M::RemoveNeedle {} | M::FixCatheter {} => self.attempt_running()?,
            M::RotateBevel { deg } => {
                if !(deg.is_finite() && deg.abs() <= 180.0) {
                    return Err(Refusal::bad("deg must be within -180..180"));
                }
                self.attempt_running()?
            }
            M::AdvanceCatheter { mm } | M::WithdrawCatheter { mm } => {
                if !(mm.is_finite() && (0.0..=50.0).contains(&mm)) {
                    return Err(Refusal::bad("mm must be within 0..50"));
                }
                self.attempt_running()?
            }
            M::SetSyringe { fitted, contents } => {
                let contents_sent = contents.is_none_or(|c| {
                    self.command(Command::SetContents(crate::recording::contents_of(c)))
                });
                contents_sent && self.command(Command::SetSyringe(fitted))
            }
            M::SetPlunger { pressed, press } => {
                let press = press.unwrap_or(1.0);
                if !(press.is_finite() && (0.0..=1.0).contains(&press)) {
                    return Err(Refusal::bad("press must be a number from 0 to 1"));
                }
                self.command(Command::SetPress(press)) && self.command(Command::SetPlunger(pressed))
            }
            M::SetInfluences { influences: i } => {
                let inf = crate::recording::influences_of(i);
                inf.check().map_err(|e| Refusal::bad(e.to_string()))?;
                if self.scored_attempt_running() {
                    return Err(Refusal {
                        code: "settings_locked",
                        message: "the sliders are fixed during a scored attempt: end it, or \
                            start a practice attempt to move them"
                            .into(),
                    });
                }
                self.command(Command::SetInfluences(inf))
            }
            M::HandTarget {
                position_mm,
                vertical_deg,
                horizontal_deg,
                buttons,
            } => {
                let p = Vector3::from(position_mm)
                    / self.shared.servo_config.patient_from_device.scaling();
                if !p.iter().all(|v| v.is_finite() && v.abs() <= 300.0) {
                    return Err(Refusal::bad(
                        "position_mm must be finite and within 300 mm of the insertion site",
                    ));
                }
                if !(vertical_deg.is_finite()
                    && horizontal_deg.is_finite()
                    && vertical_deg.abs() <= 80.0
                    && horizontal_deg.abs() <= 80.0)
                {
                    return Err(Refusal::bad(
                        "vertical_deg and horizontal_deg must be within -80..80",
                    ));
                }
                if buttons > 3 {
                    return Err(Refusal::bad(
                        "buttons takes bit 0 (button 1) and bit 1 (button 2) only",
                    ));
                }
                let dir = NeedleAngles {
                    vertical_deg,
                    horizontal_deg,
                }
                .direction();
                let rotation =
                    UnitQuaternion::rotation_between(&Vector3::new(0.0, 0.0, -1.0), &dir)
                        .unwrap_or_else(UnitQuaternion::identity);
                self.command(Command::Device(DeviceCommand::HandTarget {
                    position_mm: p,
                    rotation,
                    buttons,
                }))
            }
        };
        if sent {
            Ok(())
        } else {
            Err(Refusal {
                code: "busy",
                message: "the servo loop's command queue is full; try again".into(),
            })
        }
    }

    pub(super) fn start_session(
        &mut self,
        trainee: String,
        patient: proto::PatientSpec,
        mode: String,
        options: proto::SessionOptions,
    ) -> Result<(), Refusal> {
        let trainee = trainee.trim().to_owned();
        if trainee.is_empty()
            || trainee.chars().count() > 64
            || trainee.chars().any(char::is_control)
        {
            return Err(Refusal::bad("trainee must be 1 to 64 printable characters"));
        }
        if mode.is_empty()
            || mode.len() > 32
            || !mode.bytes().all(|b| b.is_ascii_lowercase() || b == b'_')
        {
            return Err(Refusal::bad(
                "mode must be a snake_case name such as needle_insertion",
            ));
        }
        let p = plausible_patient(patient.weight_kg, patient.height_m, patient.age_years)
            .map_err(Refusal::bad)?;
        let needle = Needle::from_gauge(
            &self.shared.params.needles,
            tip_type(options.tip),
            &options.gauge,
        )
        .map_err(|e| Refusal::bad(e.to_string()))?;
        let seed = options
            .seed
            .unwrap_or_else(|| (tuohy_haptics::rt::monotonic_ns() % u64::from(u32::MAX)) as u32);
        let shared = Arc::clone(&self.shared);
        let stiffness = shared
            .servo_config
            .model_stiffness_limit_n_per_mm(shared.facts.max_stiffness_n_per_mm);
        let model = model_for(
            &shared.params,
            &p,
            needle,
            u64::from(seed),
            options.false_lor,
            stiffness,
            options.spine_flexion,
        )?;
        // The loop's syringe needs every tissue the tip can be in: a model it does not cover
        // would be felt with the previous patient's resistances.
        tuohy_haptics::syringe::check_model(&model).map_err(|e| Refusal {
            code: "syringe",
            message: e.to_string(),
        })?;
        let trainer_mode = parse_mode(&mode)?;
        // The seed and the sex it draws are kept with the session (and its recording), so that a
        // replay builds the same patient.
        let options = proto::SessionOptions {
            seed: Some(seed),
            sex: Some(
                options
                    .sex
                    .unwrap_or_else(|| tuohy_trainer::Sex::drawn(u64::from(seed))),
            ),
            ..options
        };
        let trainer = tuohy_trainer::Trainer::new(
            trainer_config(
                trainer_mode,
                &patient,
                &options,
                shared.servo_config.patient_from_device.isometry.rotation,
            ),
            &self.catalogue,
            model.stack(),
            model.spine(),
        )
        .map_err(|e| Refusal::bad(e.to_string()))?;
        if shared.latest.borrow().as_ref().is_some_and(|l| l.in_tissue) {
            return Err(Refusal { code: "needle_in_patient", message: "withdraw the needle from the patient first: a new patient can only be loaded with the needle out".into() });
        }
        // Only this thread pushes models: a free slot seen now is still free at the push.
        if self.models.slots() == 0 {
            return Err(Refusal {
                code: "busy",
                message: "a new patient is still being loaded; try again".into(),
            });
        }
        self.finish_session(proto::Outcome::Interrupted);
        // Never an attempt without a recording: the folder must take a file now.
        self.probe_recordings()?;
        let started = proto::Time::from_ns(tuohy_haptics::rt::monotonic_ns());
        let recording = format!("session-{}.mcap", (crate::store::now_s() * 1000.0) as u64);
        let pview = patient_view(&shared.params, &p);
        let stored = shared
            .store
            .begin_session(&trainee, &mode, &pview, &options, &recording)
            .map_err(|e| Refusal {
                code: "store",
                message: e.to_string(),
            })?;
        let id = u32::try_from(stored).map_err(|_| Refusal {
            code: "store",
            message: format!("session id {stored} does not fit the protocol"),
        })?;
        let anatomy = trainer.anatomy().clone();
        self.trainer_view = Some(TrainerView {
            session: id,
            state: trainer.state(),
            anatomy: anatomy.clone(),
            path: None,
        });
        let path = model.spine().map(|spine| {
            let bottom = stack_bottom_mm(model.stack());
            Box::new(TissuePathCaster::new(
                spine,
                shared.layer_names.clone(),
                bottom,
            ))
        });
        let view = proto::SessionView {
            id,
            trainee: trainee.clone(),
            mode,
            options,
            patient: pview,
            started,
            outcome: proto::Outcome::Running,
        };
        self.sessions.current = Some(view.clone());
        self.sessions.events.clear();
        // The recorder and the trainer before the model: both must have its very first sample.
        let generation = self.models_pushed.wrapping_add(1);
        self.start_recording(&view, &recording, generation, &anatomy)?;
        let _sent = self
            .to_pump
            .send(PumpMsg::Start {
                trainer: Box::new(trainer),
                session: id,
                generation,
                path,
            })
            .is_ok();
        // A new attempt starts with the needle bare in hand: no syringe left on from the last.
        let _sent = self.command(Command::SetSyringe(false))
            && self.command(Command::SetPlunger(false))
            && self.command(Command::SetPalpation(false));
        // Else the patient has no back to feel.
        let _full = self.surfaces.push(Box::new(anatomy.clone())).is_err();
        shared
            .tool
            .store(tool_code(proto::Tool::Tuohy), Ordering::Relaxed);
        if self.models.push(Box::new(model)).is_err() {
            return Err(Refusal::bad("the new patient could not be loaded"));
        }
        self.models_pushed = generation;
        shared.sessions_started.fetch_add(1, Ordering::Relaxed);
        shared.notify(&proto::ServerMessage::Session {
            session: view.clone(),
            anatomy: Some(anatomy),
        });
        tracing::info!(session = view.id, trainee = %trainee, mode = %view.mode, seed, "session started");
        self.publish(proto::Event {
            kind: proto::EventKind::SessionStarted,
            time: started,
            depth_mm: 0.0,
            layer: None,
            detail: format!("session {} started for {trainee}", view.id),
        });
        Ok(())
    }

    /// Ends the running session, if any; true if one was running.
    pub(super) fn finish_session(&mut self, outcome: proto::Outcome) -> bool {
        let running = match self.sessions.current.as_ref() {
            Some(view) if view.outcome == proto::Outcome::Running => Some(view.id),
            _ => None,
        };
        let Some(id) = running else { return false };
        // The trainer's summary, once the pump has given it every sample so far; what the pump
        // published before it answered goes into the log while the session still runs.
        let (reply, summary) = std::sync::mpsc::sync_channel(1);
        let summary = self
            .to_pump
            .send(PumpMsg::Finish { session: id, reply })
            .ok()
            .and_then(|()| summary.recv_timeout(Duration::from_secs(2)).ok())
            .flatten();
        self.take_from_pump();
        if let Some(view) = self.sessions.current.as_mut() {
            view.outcome = outcome;
        }
        tracing::info!(session = id, ?outcome, "session ended");
        self.publish(proto::Event {
            kind: proto::EventKind::SessionEnded,
            time: proto::Time::from_ns(tuohy_haptics::rt::monotonic_ns()),
            depth_mm: 0.0,
            layer: None,
            detail: match outcome {
                proto::Outcome::Interrupted => format!("session {id} interrupted"),
                _ => format!("session {id} ended"),
            },
        });
        let dropped = self.finish_recording();
        let events: Vec<proto::Event> = self.sessions.events.iter().cloned().collect();
        let view = self.sessions.current.clone();
        let shared = Arc::clone(&self.shared);
        if let Err(e) =
            shared
                .store
                .end_session(i64::from(id), outcome, &events, summary.as_ref(), dropped)
        {
            tracing::error!(session = id, error = %e, "the session's end could not be stored");
        }
        let anatomy = self.trainer_view.take().map(|v| v.anatomy);
        if let Some(view) = view {
            shared.notify(&proto::ServerMessage::Session {
                session: view.clone(),
                anatomy,
            });
            if let Some(summary) = summary {
                let history = shared.store.summaries_of(&view.trainee).unwrap_or_default();
                tracing::info!(session = id, score = summary.score, outcome = ?summary.outcome, "attempt summed up");
                shared.notify(&proto::ServerMessage::Summary {
                    session: id,
                    status: tuohy_trainer::status(&history),
                    summary,
                });
            }
        }
        true
    }

    /// An event of the station's own (a session's start or end): into the session's log and
    /// its recording, and to every client.
    pub(super) fn publish(&mut self, event: proto::Event) {
        self.record(RecMsg::Event(event.clone()));
        // No receiver is not an error: nobody is watching.
        let _nobody = self.shared.events.send(event.clone()).is_err();
        self.log(event);
    }

    /// Keeps an event in the session's log (for late clients' snapshots and the store): only a
    /// running session logs events (and its own end).
    pub(super) fn log(&mut self, event: proto::Event) {
        let s = &mut self.sessions;
        if s.current.as_ref().is_some_and(|v| {
            v.outcome == proto::Outcome::Running || event.kind == proto::EventKind::SessionEnded
        }) {
            if s.events.len() == SNAPSHOT_EVENTS {
                s.events.pop_front();
            }
            s.events.push_back(event);
        }
    }

    /// The session so far, with the running attempt's last `tissue_path`.
    pub(super) fn snapshot(&self) -> Snapshot {
        let session = self.sessions.current.clone();
        let view = self
            .trainer_view
            .as_ref()
            .filter(|v| session.as_ref().is_some_and(|s| s.id == v.session));
        Snapshot {
            tissue_path: view.and_then(|v| v.path.clone()),
            message: proto::ServerMessage::Snapshot {
                session,
                events: self.sessions.events.iter().cloned().collect(),
                trainer: view.map(|v| v.state.clone()),
                anatomy: view.map(|v| v.anatomy.clone()),
            },
        }
    }

    /// Claims control for client `id`; false if another client has it.
    pub(super) fn claim_control(&mut self, id: u64) -> bool {
        let c = self.shared.controller.load(Ordering::SeqCst);
        if (c != 0 && c != id) || self.shared.stopping.load(Ordering::SeqCst) {
            return false;
        }
        self.shared.controller.store(id, Ordering::SeqCst);
        self.shared.arm.arm();
        tracing::info!(client = id, "controller connected; force armed");
        true
    }

    /// Releases control held by `id` (its handle has already zeroed the force): the plunger is
    /// let go and the session ends as interrupted, before any other client can claim control.
    pub(super) fn release_control(&mut self, id: u64) {
        if self.shared.controller.load(Ordering::SeqCst) != id {
            return;
        }
        self.shared.arm.disarm();
        self.command(Command::SetPlunger(false));
        self.finish_session(proto::Outcome::Interrupted);
        self.shared.controller.store(0, Ordering::SeqCst);
        let _mine =
            self.shared
                .releasing
                .compare_exchange(id, 0, Ordering::SeqCst, Ordering::SeqCst);
        tracing::info!(client = id, "controller left; force zeroed");
    }

    /// A recording could not be written (the disk is full, or refuses): the attempt stops at
    /// once with the force at zero, every client is told in words, health turns degraded with
    /// the reason, and the session is stored as interrupted with what reached the disk.
    /// A failure that comes after its session's recording was closed (the file failed as it
    /// was finished, or the session ended meanwhile) stops nothing: health says so, and a force
    /// its recorder cut comes back with the next recording (now, if a newer one already runs).
    pub(super) fn recording_failed(&mut self, session: u32, error: &str, disarmed: bool) {
        let reason = format!("the recording of session {session} failed: {error}");
        if self.recording.as_ref().map(|r| r.session) != Some(session) {
            tracing::error!(session, %error, "a finished session's recording failed");
            self.shared.problem.send_replace(Some(reason));
            if disarmed {
                if self.recording.is_some() {
                    self.arm_controller();
                } else {
                    self.disarmed_for_recording = true;
                }
            }
            return;
        }
        self.shared.arm.disarm();
        self.disarmed_for_recording = true;
        self.command(Command::SetPlunger(false));
        tracing::error!(session, %error, "the recording failed: the attempt stops, force off");
        self.shared.problem.send_replace(Some(reason));
        self.shared.notify(&proto::ServerMessage::Error {
            code: "recording_failed".into(),
            message: format!(
                "The attempt has stopped and the force is off: its recording could not be written ({error}). What was recorded is kept. Free some disk space before starting again."
            ),
        });
        let running = self.sessions.current.as_ref().map(|v| (v.id, v.outcome));
        if running == Some((session, proto::Outcome::Running)) {
            self.finish_session(proto::Outcome::Interrupted);
        }
    }
}
