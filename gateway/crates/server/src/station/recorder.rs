//! A session's recording: its folder probed, its recorder thread fed and finished.

use super::*;

/// The recording of the session in progress: its thread and the channel that feeds it.
pub(super) struct Recording {
    /// Its session.
    pub(super) session: u32,
    /// The station's count of samples the recorder had no room for, when this one began.
    pub(super) dropped_before: u64,
    pub(super) tx: std::sync::mpsc::SyncSender<RecMsg>,
    pub(super) thread:
        std::thread::JoinHandle<Result<std::path::PathBuf, crate::recording::RecordError>>,
}

/// What the recorder thread is given.
pub(super) enum RecMsg {
    Sample(Box<Sample>),
    Event(proto::Event),
    Command(crate::recording::CommandRecord),
    Trainer(u64, tuohy_trainer::TrainerEvent),
    TissuePath(proto::TissuePath),
    /// The attempt has ended: no more samples belong to this recording.
    EndOfSamples,
}

/// The probe a session's start writes to its recordings' folder, bytes: an attempt needs room.
pub(super) const PROBE_BYTES: usize = 64 * 1024;

/// How many messages may wait for the recorder (4 s of samples).
pub(super) const RECORDER_QUEUE: usize = 4096;

impl Station {
    pub(super) fn record(&self, msg: RecMsg) {
        if let Some(r) = &self.recording {
            let _full = r.tx.try_send(msg).is_err();
        }
    }

    /// Checks that the recordings' folder takes a file: a probe of [`PROBE_BYTES`] written and
    /// removed (a full disk refuses the write itself: the filesystem reserves the blocks then,
    /// so no fsync is needed, and none holds up the caller). A folder that cannot be made or
    /// written, or a disk with less room than the probe, refuses the attempt before it starts.
    pub(super) fn probe_recordings(&self) -> Result<(), Refusal> {
        use std::io::Write as _;
        let dir = &self.shared.recordings_dir;
        let refuse = |e: std::io::Error| Refusal {
            code: "recording",
            message: format!(
                "cannot record a session in {}: {e}; the attempt was not started",
                dir.display()
            ),
        };
        std::fs::create_dir_all(dir).map_err(refuse)?;
        let probe = dir.join(".probe");
        let written =
            std::fs::File::create(&probe).and_then(|mut f| f.write_all(&[0u8; PROBE_BYTES]));
        let removed = std::fs::remove_file(&probe);
        written.map_err(refuse)?;
        removed.map_err(refuse)
    }

    /// Opens the session's MCAP file and starts its recorder thread.
    pub(super) fn start_recording(
        &mut self,
        view: &proto::SessionView,
        file: &str,
        generation: u32,
        anatomy: &tuohy_trainer::Anatomy,
    ) -> Result<(), Refusal> {
        let refuse = |e: String| Refusal {
            code: "recording",
            message: format!("cannot record the session: {e}"),
        };
        let shared = &self.shared;
        std::fs::create_dir_all(&shared.recordings_dir)
            .map_err(|e| refuse(format!("{}: {e}", shared.recordings_dir.display())))?;
        let path = shared.recordings_dir.join(file);
        let setup = crate::recording::Setup {
            session: view.clone(),
            device: view_of(&shared.facts),
            motion_scale: shared.servo_config.patient_from_device.scaling(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            parameter_files: shared.params.files.clone(),
            anatomy: Some(anatomy.clone()),
            records_syringe: true,
            syringe_device: shared.syringe_view.clone(),
        };
        let mut recorder = crate::recording::Recorder::create(&path, &setup, view.started.as_ns())
            .map_err(|e| refuse(e.to_string()))?;
        let shared = Arc::clone(&self.shared);
        let station = self.to_self.clone();
        // The session's samples are those of its own model, which the loop swaps in at the next
        // tick with the needle out: the previous patient's last ticks are not this session's.
        let (tx, rx) = std::sync::mpsc::sync_channel::<RecMsg>(RECORDER_QUEUE);
        let session = view.id;
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut samples_ended = false;
                let written = rx.iter().try_for_each(|msg: RecMsg| match msg {
                    RecMsg::Sample(s) if s.model_generation == generation && !samples_ended => {
                        recorder.tick(&s, shared.live_sample(&s))
                    }
                    RecMsg::Sample(_) => Ok(()),
                    RecMsg::EndOfSamples => {
                        samples_ended = true;
                        Ok(())
                    }
                    RecMsg::Event(e) => recorder.event(&e),
                    RecMsg::Command(c) => recorder.command(&c),
                    RecMsg::Trainer(t_ns, e) => recorder.trainer(t_ns, &e),
                    RecMsg::TissuePath(p) => recorder.tissue_path(&p),
                });
                let finished = written.and_then(|()| recorder.finish());
                if let Err(e) = &finished {
                    // The feed stops here (the pump counts what it can no longer send), and the
                    // force is cut now: the station thread does the rest.
                    drop(rx);
                    let running = shared.recording_session.load(Ordering::SeqCst) == session;
                    if running {
                        shared.arm.disarm();
                    }
                    let _stopped = station
                        .send(Request::RecordingFailed {
                            session,
                            error: e.to_string(),
                            disarmed: running,
                        })
                        .is_err();
                }
                finished
            })
            .map_err(|e| refuse(e.to_string()))?;
        let _stopped = self
            .to_pump
            .send(PumpMsg::Recorder(Some(tx.clone())))
            .is_err();
        self.shared
            .recording_session
            .store(session, Ordering::SeqCst);
        self.recording = Some(Recording {
            session,
            dropped_before: self.shared.recorder_dropped.load(Ordering::Relaxed),
            tx,
            thread,
        });
        tracing::info!(session = view.id, path = %path.display(), "recording");
        // A recording runs again: the station is no longer degraded, and force may return.
        self.shared.problem.send_replace(None);
        if std::mem::take(&mut self.disarmed_for_recording) {
            self.arm_controller();
        }
        Ok(())
    }

    /// Closes the recording's feed; its thread writes what is queued, finishes the file and
    /// says so in the log (joined at shutdown, never on the async side).
    /// Returns the samples of this recording the recorder had no room for (0 under normal load).
    pub(super) fn finish_recording(&mut self) -> u64 {
        let _stopped = self.to_pump.send(PumpMsg::Recorder(None)).is_err();
        self.shared.recording_session.store(0, Ordering::SeqCst);
        let Some(Recording {
            session,
            dropped_before,
            tx,
            thread,
        }) = self.recording.take()
        else {
            return 0;
        };
        drop(tx);
        let dropped = self
            .shared
            .recorder_dropped
            .load(Ordering::Relaxed)
            .saturating_sub(dropped_before);
        let shared = Arc::clone(&self.shared);
        let waiter = std::thread::spawn(move || match thread.join() {
            Ok(Ok(path)) => {
                tracing::info!(path = %path.display(), dropped_samples = dropped, "session saved");
                // Closed: the hub's outbox row can carry its hash now.
                match crate::hub_link::seal(shared.store.as_ref(), i64::from(session), &path) {
                    Ok(()) => shared.hub_wake.ring(),
                    Err(e) => {
                        tracing::error!(session, error = %e, "the recording cannot be sealed for the hub")
                    }
                }
            }
            Ok(Err(e)) => tracing::error!(error = %e, "the session's recording failed"),
            Err(_) => tracing::error!("the recorder thread panicked"),
        });
        self.finishing.push(waiter);
        dropped
    }
}
