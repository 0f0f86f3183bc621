//! The pump: drains the loop's rings, feeds the trainer, the recorder and the clients.

use super::*;

/// How many recent samples each published snapshot carries for the plots (250 ms at 1 kHz:
/// a client at 30 Hz needs 34).
pub(super) const WINDOW: usize = 250;

/// A sample's plot values, with its sequence number.
#[derive(Debug, Clone, Copy)]
pub(super) struct Point {
    pub(super) seq: u64,
    pub(super) t_ns: u64,
    pub(super) depth_mm: f32,
    pub(super) force_n: f32,
    pub(super) pressure_kpa: f32,
}

/// The newest sample, already encoded for the wire, and the samples just before it.
#[derive(Debug)]
pub struct Latest {
    /// Its tick.
    pub tick: u32,
    /// The sample as JSON ([`proto::LiveSample`]).
    pub json: String,
    /// Its sequence number (every sample the pump has seen, counted).
    pub seq: u64,
    /// Whether the needle was in the patient.
    pub in_tissue: bool,
    /// The last [`WINDOW`] samples' plot values, oldest first, ending with this one.
    recent: Arc<[Point]>,
}

impl Latest {
    /// The samples after `after_seq` (those still in the window), as columns, and the newest
    /// sequence number. Lock-free: the window is this snapshot's own.
    pub fn recent_since(&self, after_seq: u64) -> (proto::SampleColumns, u64) {
        let mut cols = proto::SampleColumns::default();
        let first = self.recent.partition_point(|p| p.seq <= after_seq);
        let Some(p0) = self.recent.get(first) else {
            return (cols, after_seq.max(self.seq));
        };
        cols.t0 = proto::Time::from_ns(p0.t_ns);
        for p in &self.recent[first..] {
            cols.dt_ms.push(((p.t_ns - p0.t_ns) as f64 * 1e-6) as f32);
            cols.depth_mm.push(p.depth_mm);
            cols.force_n.push(p.force_n);
            cols.pressure_kpa.push(p.pressure_kpa);
        }
        (cols, self.seq)
    }
}

/// How the model's event bits read on the wire.
pub(super) const EVENT_KINDS: [(u32, proto::EventKind, &str); 8] = [
    (
        Events::CONTACT,
        proto::EventKind::Contact,
        "the needle touched the skin",
    ),
    (
        Events::PUNCTURE,
        proto::EventKind::Puncture,
        "a layer was punctured",
    ),
    (
        Events::ENTERED_LAYER,
        proto::EventKind::EnteredLayer,
        "the tip reached a new layer",
    ),
    (
        Events::LOSS_OF_RESISTANCE,
        proto::EventKind::LossOfResistance,
        "the tip entered the epidural space",
    ),
    (
        Events::DURAL_PUNCTURE,
        proto::EventKind::DuralPuncture,
        "the dura was punctured",
    ),
    (
        Events::BONE_CONTACT,
        proto::EventKind::BoneContact,
        "the tip met bone",
    ),
    (
        Events::FALSE_LOR,
        proto::EventKind::FalseLossOfResistance,
        "a false loss of resistance",
    ),
    (
        Events::EXIT,
        proto::EventKind::Exit,
        "the needle left the skin",
    ),
];

/// What the pump is told by the station thread. The trainer lives on the pump thread and sees
/// the samples and the trainee's commands in one order, which the recording keeps: a replay
/// gives the same events, score and metrics.
pub(super) enum PumpMsg {
    /// A new attempt, for the samples of model `generation`.
    Start {
        trainer: Box<tuohy_trainer::Trainer>,
        session: u32,
        generation: u32,
        /// The tissues along the needle's path, where the session's model has a spine.
        path: Option<Box<TissuePathCaster>>,
    },
    /// A trainee's command: applied before the next sample (live), or before the first sample
    /// at or after `at_ns` (a replay, at the recorded point).
    Command {
        command: tuohy_trainer::Command,
        record: crate::recording::CommandRecord,
        at_ns: Option<u64>,
    },
    /// The attempt of `session` ends: its summary, once the samples so far are in.
    Finish {
        session: u32,
        reply: mpsc::SyncSender<Option<tuohy_trainer::Summary>>,
    },
    /// The feed of the recording in progress (none between sessions): sent before the session's
    /// model goes to the loop, so that the recording has its very first sample.
    Recorder(Option<mpsc::SyncSender<RecMsg>>),
}

/// The attempt the pump is following.
pub(super) struct Attempt {
    pub(super) trainer: Box<tuohy_trainer::Trainer>,
    pub(super) session: u32,
    pub(super) generation: u32,
    pub(super) pending: Vec<(
        tuohy_trainer::Command,
        crate::recording::CommandRecord,
        Option<u64>,
    )>,
    pub(super) events: Vec<tuohy_trainer::TrainerEvent>,
    /// Casts the needle's path for the cross-section (none without the model's spine).
    pub(super) path: Option<Box<TissuePathCaster>>,
}

/// The trainer's view for late clients: its state and the patient's anatomy.
#[derive(Debug, Clone)]
pub(super) struct TrainerView {
    pub(super) session: u32,
    pub(super) state: tuohy_trainer::TrainerState,
    pub(super) anatomy: tuohy_trainer::Anatomy,
    /// The last `tissue_path` message sent, as JSON.
    pub(super) path: Option<Arc<str>>,
}

/// The pump thread's own state.
pub(super) struct Pump {
    /// What every side reads; the pump writes the newest sample and the replay's check.
    shared: Arc<Shared>,
    /// To the station thread: the events for its log, the trainer's state for its snapshots.
    station: mpsc::Sender<Request>,
    /// From the station thread.
    messages: mpsc::Receiver<PumpMsg>,
    /// Set at shutdown.
    stop: Arc<AtomicBool>,
    /// The attempt whose samples the trainer follows.
    attempt: Option<Attempt>,
    /// The running recording's feed.
    recorder: Option<mpsc::SyncSender<RecMsg>>,
}

impl Pump {
    pub(super) fn new(
        shared: Arc<Shared>,
        station: mpsc::Sender<Request>,
        messages: mpsc::Receiver<PumpMsg>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            shared,
            station,
            messages,
            stop,
            attempt: None,
            recorder: None,
        }
    }

    /// An event of the loop's: into the recording and the session's log, and to every client.
    /// The log first: a client that subscribes after the broadcast asks for its snapshot after
    /// the event reached the station thread, so the snapshot has it.
    fn publish(&self, event: proto::Event) {
        if let Some(tx) = &self.recorder {
            let _full = tx.try_send(RecMsg::Event(event.clone())).is_err();
        }
        let _stopped = self.station.send(Request::Logged(event.clone())).is_err();
        // No receiver is not an error: nobody is watching.
        let _nobody = self.shared.events.send(event).is_err();
    }

    fn sample_events(&self, s: &Sample) {
        let m = &s.model;
        for &(bit, kind, detail) in &EVENT_KINDS {
            if m.events.has(bit) {
                let layer = self.shared.layer_name(m.layer);
                let detail = match &layer {
                    Some(l) => format!("{detail} ({}, {:.1} mm)", l.replace('_', " "), m.depth_mm),
                    None => detail.to_owned(),
                };
                self.publish(proto::Event {
                    kind,
                    time: proto::Time::from_ns(s.t_ns),
                    depth_mm: m.depth_mm,
                    layer,
                    detail,
                });
            }
        }
    }

    /// Drains the loop's rings every millisecond until stopped.
    pub(super) fn run(
        mut self,
        mut samples: rtrb::Consumer<Sample>,
        mut retired: rtrb::Consumer<Box<Model>>,
        mut retired_surfaces: rtrb::Consumer<Box<dyn tuohy_haptics::servo::Surface>>,
    ) {
        let mut seen_generation: Option<u32> = None;
        let mut seq: u64 = 0;
        let mut window: VecDeque<Point> = VecDeque::with_capacity(WINDOW);
        while !self.stop.load(Ordering::Relaxed) {
            let mut newest = None;
            self.take_messages();
            while let Ok(s) = samples.pop() {
                seq += 1;
                if let Some(check) = &self.shared.replay_check {
                    check.check(&s);
                }
                // The first sample of a newer model: its attempt's start and its recording's
                // feed are already sent.
                if seen_generation != Some(s.model_generation) {
                    seen_generation = Some(s.model_generation);
                    self.take_messages();
                }
                if let Some(mut a) = self.attempt.take_if(|a| a.generation == s.model_generation) {
                    self.attempt_sample(&mut a, &s);
                    self.attempt_path(&mut a, &s);
                    self.attempt = Some(a);
                }
                if let Some(tx) = &self.recorder
                    && tx.try_send(RecMsg::Sample(Box::new(s))).is_err()
                {
                    self.shared.recorder_dropped.fetch_add(1, Ordering::Relaxed);
                }
                if s.model.events.0 != 0 {
                    self.sample_events(&s);
                }
                if window.len() == WINDOW {
                    window.pop_front();
                }
                window.push_back(Point {
                    seq,
                    t_ns: s.t_ns,
                    depth_mm: s.model.depth_mm as f32,
                    force_n: s.model.force.axial_n as f32,
                    // The gauge: the syringe barrel's pressure while the plunger is held.
                    pressure_kpa: if s.plunger_pressed && s.syringe_fitted {
                        s.syringe.pressure_kpa as f32
                    } else {
                        0.0
                    },
                });
                newest = Some(s);
            }
            if let Some(s) = newest {
                let sample = self.shared.live_sample(&s);
                // Encoded once here rather than once per client; the window is the snapshot's
                // own, so no client ever holds a lock the pump needs.
                let json = serde_json::to_string(&sample).unwrap_or_default();
                let recent: Arc<[Point]> = window.iter().copied().collect();
                self.shared.latest.send_replace(Some(Arc::new(Latest {
                    tick: sample.tick,
                    json,
                    seq,
                    recent,
                    in_tissue: s.model.in_tissue,
                })));
            }
            while let Ok(old) = retired.pop() {
                drop(old); // freed here, off the servo thread
            }
            while let Ok(old) = retired_surfaces.pop() {
                drop(old);
            }
            // A replay played to its end: its attempt is summed up.
            if let Some(check) = &self.shared.replay_check
                && check.replayed.load(Ordering::Relaxed) >= check.expected.len() as u64
                && let Some(a) = self.attempt.take()
            {
                let _set = self.shared.replay_summary.set(a.trainer.finish()).is_ok();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Takes the station thread's messages waiting for the pump.
    fn take_messages(&mut self) {
        while let Ok(m) = self.messages.try_recv() {
            match m {
                PumpMsg::Start {
                    trainer,
                    session,
                    generation,
                    path,
                } => {
                    self.attempt = Some(Attempt {
                        trainer,
                        session,
                        generation,
                        pending: Vec::new(),
                        events: Vec::new(),
                        path,
                    });
                }
                PumpMsg::Command {
                    command,
                    record,
                    at_ns,
                } => {
                    if let Some(a) = self.attempt.as_mut() {
                        a.pending.push((command, record, at_ns));
                    }
                }
                PumpMsg::Finish { session, reply } => {
                    let summary = self
                        .attempt
                        .take_if(|a| a.session == session)
                        .map(|a| a.trainer.finish());
                    // The recording ends where the trainer's attempt ended: a replay of it sums
                    // up the same samples.
                    if let Some(tx) = &self.recorder {
                        let _gone = tx.try_send(RecMsg::EndOfSamples).is_err();
                    }
                    let _gone = reply.try_send(summary).is_err();
                }
                PumpMsg::Recorder(tx) => self.recorder = tx,
            }
        }
    }

    /// One sample of the running attempt: the commands due before it, then the sample; the
    /// trainer's events go to every client and into the recording.
    fn attempt_sample(&self, a: &mut Attempt, s: &Sample) {
        let recorder = self.recorder.as_ref();
        let mut k = 0;
        let mut commanded = false;
        while k < a.pending.len() {
            if a.pending[k].2.is_none_or(|t| t <= s.t_ns) {
                commanded = true;
                let (command, mut record, _) = a.pending.remove(k);
                a.trainer.on_command(command, &mut a.events);
                record.time = proto::Time::from_ns(s.t_ns);
                if let Some(tx) = recorder {
                    let _full = tx.try_send(RecMsg::Command(record)).is_err();
                }
            } else {
                k += 1;
            }
        }
        a.trainer.on_sample(s, &mut a.events);
        if a.events.is_empty() && !commanded {
            return;
        }
        let state = a.trainer.state();
        let _stopped = self
            .station
            .send(Request::TrainerState {
                session: a.session,
                state: state.clone(),
            })
            .is_err();
        if a.events.is_empty() {
            self.shared
                .notify(&proto::ServerMessage::TrainerState { state });
            return;
        }
        for event in a.events.drain(..) {
            if let Some(tx) = recorder {
                let _full = tx.try_send(RecMsg::Trainer(s.t_ns, event.clone())).is_err();
            }
            self.shared.notify(&proto::ServerMessage::Trainer {
                event,
                state: state.clone(),
            });
        }
    }

    /// The tissues along the needle's path after one sample of the running attempt, when the
    /// track starts or the needle turns: to every client, kept for late ones, and recorded.
    fn attempt_path(&self, a: &mut Attempt, s: &Sample) {
        let Some(path) = a.path.as_mut().and_then(|p| p.on_sample(&s.model, s.t_ns)) else {
            return;
        };
        if let Some(tx) = &self.recorder {
            let _full = tx.try_send(RecMsg::TissuePath(path.clone())).is_err();
        }
        let Ok(json) = serde_json::to_string(&proto::ServerMessage::TissuePath { path }) else {
            return;
        };
        let json: Arc<str> = Arc::from(json);
        let _stopped = self
            .station
            .send(Request::TissuePath {
                session: a.session,
                json: Arc::clone(&json),
            })
            .is_err();
        let _nobody = self.shared.notices.send(json).is_err();
    }
}
