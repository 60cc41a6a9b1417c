//! The controller's protocol state machine: frames in, frames out, no I/O.
//! See `docs/can-protocol.md` for the behaviour it implements.

use heapless::Deque;
use ncds_embedded::can::status::{FaultCode, STATUS_PAGES};
use ncds_embedded::can::vector::{MAX_FRAME_LEN, MAX_VECTOR_DIM};
use ncds_embedded::can::{
    classify, Assembler, Bus, Command, ControllerState, FrameError, Layout, Message, SeqTracker,
    StatusReport,
};

use crate::obstacles::ObstacleTable;
use crate::{Check, Clock, Policy};
use ncds_embedded::can::status::ObstacleResult;

/// Loop and protocol settings.
#[derive(Clone, Copy, Debug)]
pub struct Config {
    /// Base id of the controller's block.
    pub base: u16,
    /// Classic CAN or CAN FD vectors.
    pub bus: Bus,
    /// Loop period.
    pub period_ns: u64,
    /// No valid state for longer than this → `holding`.
    pub timeout_ns: u64,
    /// Heartbeat period of STATUS.
    pub status_period_ns: u64,
}

/// A state whose first part arrived longer ago than this many timeouts is
/// dropped as incomplete (1 s at the default 50 ms): long enough for any
/// pause of the host inside a state, short enough that a part of an old
/// state is never joined with a part of a new one that happens to reuse
/// its 8-bit `seq`.
pub const PARTIAL_EXPIRY_TIMEOUTS: u64 = 20;

impl Config {
    /// Defaults of the command line: 1 kHz, 50 ms timeout, 10 Hz status.
    pub fn new(base: u16, bus: Bus) -> Self {
        Config {
            base,
            bus,
            period_ns: 1_000_000,
            timeout_ns: 50_000_000,
            status_period_ns: 100_000_000,
        }
    }
}

/// A frame to send.
#[derive(Clone, Copy, Debug)]
pub struct OutFrame {
    /// Standard id.
    pub id: u16,
    len: u8,
    data: [u8; MAX_FRAME_LEN],
}

impl OutFrame {
    fn new(id: u16, bytes: &[u8]) -> Self {
        let mut data = [0u8; MAX_FRAME_LEN];
        data[..bytes.len()].copy_from_slice(bytes);
        OutFrame {
            id,
            len: bytes.len() as u8,
            data,
        }
    }
    /// The frame's data.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// A received frame, independent of the driver's frame type.
#[derive(Clone, Copy, Debug)]
pub struct RxFrame<'a> {
    /// Raw id (11 or 29 bits).
    pub id: u32,
    /// 29-bit id.
    pub extended: bool,
    /// Remote transmission request.
    pub remote: bool,
    /// Data bytes.
    pub data: &'a [u8],
}

/// What the host asked of the loop beyond the frames it answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Keep running.
    Continue,
    /// Re-read and re-validate the image (COMMAND reload).
    Reload,
    /// Stop (COMMAND stop).
    Stop,
}

/// Number of 1 µs histogram bins of [`ComputeStats`] (the last one collects
/// everything longer).
pub const HISTOGRAM_BINS: usize = 512;

/// Compute time of answered states, for the exit summary and benchmarks.
#[derive(Clone, Debug)]
pub struct ComputeStats {
    /// States answered with `f(x)`.
    pub count: u64,
    /// Sum of compute times, ns.
    pub total_ns: u64,
    /// Longest compute time, ns.
    pub max_ns: u64,
    /// Counts per 1 µs bin.
    pub histogram: [u32; HISTOGRAM_BINS],
}

impl ComputeStats {
    const fn new() -> Self {
        ComputeStats {
            count: 0,
            total_ns: 0,
            max_ns: 0,
            histogram: [0; HISTOGRAM_BINS],
        }
    }

    fn record(&mut self, ns: u64) {
        self.count += 1;
        self.total_ns += ns;
        self.max_ns = self.max_ns.max(ns);
        let bin = ((ns / 1000) as usize).min(HISTOGRAM_BINS - 1);
        self.histogram[bin] += 1;
    }

    /// Upper edge (µs) of the bin holding quantile `q` (0…1), or 0 if empty.
    pub fn quantile_us(&self, q: f64) -> u64 {
        let target = ((q * self.count as f64) as u64 + 1).min(self.count.max(1));
        let mut seen = 0u64;
        for (i, n) in self.histogram.iter().enumerate() {
            seen += *n as u64;
            if seen >= target {
                return i as u64 + 1;
            }
        }
        0
    }
}

/// States a loop period answers at most: the newest this many of those
/// completed in it. A loop up to three periods late (a busy host, an
/// emulated CPU) still answers every state; under sustained overload the
/// oldest are dropped and counted (`overload_dropped`).
pub const ANSWERS_PER_PERIOD: usize = 4;

/// The accepted states waiting for their answer, oldest first.
struct AnswerRing {
    seq: [u8; ANSWERS_PER_PERIOD],
    x: [[f32; MAX_VECTOR_DIM]; ANSWERS_PER_PERIOD],
    /// Whether the slot's state is answered with `f(x)`; `false`: with
    /// zeros (a pose whose quaternion is not a rotation).
    valid: [bool; ANSWERS_PER_PERIOD],
    head: usize,
    len: usize,
}

impl AnswerRing {
    const fn new() -> Self {
        AnswerRing {
            seq: [0; ANSWERS_PER_PERIOD],
            x: [[0.0; MAX_VECTOR_DIM]; ANSWERS_PER_PERIOD],
            valid: [false; ANSWERS_PER_PERIOD],
            head: 0,
            len: 0,
        }
    }

    /// Keeps a state to answer (`valid`: with `f(x)`, else with zeros);
    /// returns whether the oldest one, a valid state, was dropped to make
    /// room (a dropped zero answer belongs to a state already counted as
    /// rejected).
    fn push(&mut self, seq: u8, x: &[f32], valid: bool) -> bool {
        let full = self.len == ANSWERS_PER_PERIOD;
        let dropped_valid = full && self.valid[self.head];
        if full {
            self.head = (self.head + 1) % ANSWERS_PER_PERIOD;
            self.len -= 1;
        }
        let slot = (self.head + self.len) % ANSWERS_PER_PERIOD;
        self.seq[slot] = seq;
        self.valid[slot] = valid;
        if valid {
            self.x[slot][..x.len()].copy_from_slice(x);
        }
        self.len += 1;
        dropped_valid
    }

    /// The oldest state's slot, taken out of the ring.
    fn pop(&mut self) -> Option<usize> {
        (self.len > 0).then(|| {
            let slot = self.head;
            self.head = (self.head + 1) % ANSWERS_PER_PERIOD;
            self.len -= 1;
            slot
        })
    }
}

/// Outgoing frames one event can produce: one velocity vector (an answer or
/// the zero velocity of a stale hold, never both) and two status bursts.
/// The runner drains the outbox after every event.
const OUTBOX: usize = MAX_VECTOR_DIM + 2 * STATUS_PAGES as usize;

/// The controller: owns the policy (if the image was valid), the counters
/// and the outgoing queue.
pub struct Controller<P> {
    cfg: Config,
    /// The policy with the layouts of its state and of its answer (the
    /// same but for pose models: 7 pose components in, a 6-component twist
    /// out).
    policy: Option<(P, Layout, Layout)>,
    report: StatusReport,
    assembler: Assembler,
    seqs: SeqTracker,
    commanded_hold: bool,
    stale: bool,
    last_valid_ns: Option<u64>,
    /// Arrival of the first part of the pending incomplete state.
    pending_since_ns: Option<u64>,
    /// Accepted complete states not yet answered, oldest first: a ring of
    /// [`ANSWERS_PER_PERIOD`] slots (`seq` and components).
    to_answer: AnswerRing,
    last_seq: u8,
    next_status_ns: u64,
    outbox: Deque<OutFrame, OUTBOX>,
    stats: ComputeStats,
    /// The obstacles every answer avoids (empty at boot and reload).
    obstacles: ObstacleTable,
}

fn bump(c: &mut u16, by: u16) {
    *c = c.wrapping_add(by);
}

impl<P: Policy> Controller<P> {
    /// Boots with the validated image, or in `fault` with the defect's code.
    /// `previous` carries counters over a reload.
    ///
    /// Inlined: built in its caller's frame, the controller (its outbox and
    /// histogram, ≈ 9 KB) is not also copied through a frame of its own,
    /// which on the MCU added 10 KB to the stack high-water mark.
    #[inline(always)]
    pub fn new(cfg: Config, image: Result<P, u8>, previous: Option<&StatusReport>) -> Self {
        let mut report = previous.copied().unwrap_or(StatusReport::booting());
        let policy = match image {
            Ok(p) => match (
                Layout::new(p.dim(), cfg.bus),
                Layout::new(p.out_dim(), cfg.bus),
            ) {
                (Some(layout), Some(out)) => {
                    report.state = ControllerState::Running;
                    report.detail = FaultCode::NONE;
                    report.model_id = p.model_id();
                    Some((p, layout, out))
                }
                _ => {
                    report.state = ControllerState::Fault;
                    report.detail = FaultCode::IMAGE_UNSUPPORTED_DIM;
                    report.model_id = 0;
                    None
                }
            },
            Err(code) => {
                report.state = ControllerState::Fault;
                report.detail = code;
                report.model_id = 0;
                None
            }
        };
        let obstacles =
            ObstacleTable::new(policy.as_ref().map(|(p, _, _)| p.obstacle_dim()), cfg.bus);
        report.obstacles = obstacles.status(ObstacleResult::None, 0);
        let mut ctl = Controller {
            cfg,
            obstacles,
            policy,
            report,
            assembler: Assembler::new(),
            seqs: SeqTracker::default(),
            commanded_hold: false,
            stale: false,
            last_valid_ns: None,
            pending_since_ns: None,
            to_answer: AnswerRing::new(),
            last_seq: 0,
            next_status_ns: 0,
            outbox: Deque::new(),
            stats: ComputeStats::new(),
        };
        ctl.queue_status();
        ctl
    }

    /// The settings.
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    /// What STATUS reports now.
    pub fn report(&self) -> &StatusReport {
        &self.report
    }
    /// Compute-time statistics.
    pub fn stats(&self) -> &ComputeStats {
        &self.stats
    }
    /// The obstacle table.
    pub fn obstacles(&self) -> &ObstacleTable {
        &self.obstacles
    }
    /// The policy, if the image was valid.
    pub fn policy(&self) -> Option<&P> {
        self.policy.as_ref().map(|(p, _, _)| p)
    }
    /// Ends the controller and gives its policy back (if the image was valid).
    pub fn into_policy(self) -> Option<P> {
        self.policy.map(|(p, _, _)| p)
    }
    /// The next frame to send.
    pub fn pop_out(&mut self) -> Option<OutFrame> {
        self.outbox.pop_front()
    }
    /// Counts a loop period that overran.
    pub fn count_deadline_miss(&mut self) {
        bump(&mut self.report.counters.deadline_misses, 1);
    }
    /// Counts a frame the driver would not take (STATUS `tx_dropped`).
    pub fn count_tx_dropped(&mut self) {
        bump(&mut self.report.counters.tx_dropped, 1);
    }
    /// Counts a driver receive error (STATUS `rx_errors`).
    pub fn count_rx_error(&mut self) {
        bump(&mut self.report.counters.rx_errors, 1);
    }

    fn push_out(&mut self, id: u16, data: &[u8]) {
        // The outbox is sized for the largest burst one event makes and is
        // drained after every event, so this never drops in practice.
        if self.outbox.push_back(OutFrame::new(id, data)).is_err() {
            self.count_tx_dropped();
        }
    }

    /// Queues a STATUS burst (all pages) and advances the heartbeat.
    pub fn queue_status(&mut self) {
        self.report.heartbeat = self.report.heartbeat.wrapping_add(1);
        let id = Message::Status.id(self.cfg.base);
        for page in 0..STATUS_PAGES {
            let data = self.report.encode_page(page);
            self.push_out(id, &data);
        }
    }

    fn set_state(&mut self, state: ControllerState, detail: u8) {
        if (self.report.state, self.report.detail) != (state, detail) {
            self.report.state = state;
            self.report.detail = detail;
            self.queue_status();
        }
    }

    fn queue_velocity(&mut self, seq: u8, v: &[f32]) {
        let Some((_, _, layout)) = self.policy.as_ref() else {
            return;
        };
        let layout = *layout;
        let id = Message::Velocity.id(self.cfg.base);
        let mut buf = [0u8; MAX_FRAME_LEN];
        for part in 0..layout.parts() {
            if let Some(data) = layout.encode(seq, part, v, &mut buf) {
                self.push_out(id, data);
            }
        }
    }

    fn bad_frame(&mut self, _why: FrameError) {
        bump(&mut self.report.counters.bad_frames, 1);
    }

    /// Handles one received frame. A completed state is checked and kept
    /// for [`answer_next`](Self::answer_next).
    pub fn on_frame<K: Clock>(&mut self, clock: &mut K, frame: RxFrame<'_>) -> Request {
        if frame.extended || frame.id > 0x7FF {
            return Request::Continue; // not in any 11-bit block: someone else's
        }
        let message = match classify(self.cfg.base, frame.id as u16) {
            None => return Request::Continue,
            Some(Err(e)) => {
                self.bad_frame(e);
                return Request::Continue;
            }
            Some(Ok(m)) => m,
        };
        if frame.remote {
            self.bad_frame(FrameError::NotStandardData);
            return Request::Continue;
        }
        match message {
            Message::Command => match Command::decode(frame.data) {
                Err(e) => self.bad_frame(e),
                Ok(Command::Hold) => {
                    self.commanded_hold = true;
                    if self.policy.is_some() {
                        self.set_state(ControllerState::Holding, FaultCode::HOLD_COMMANDED);
                    }
                }
                Ok(Command::Resume) => {
                    self.commanded_hold = false;
                    self.stale = false;
                    if self.policy.is_some() {
                        self.last_valid_ns = self.last_valid_ns.map(|_| clock.now_ns());
                        self.set_state(ControllerState::Running, FaultCode::NONE);
                    }
                }
                Ok(Command::Reload) => return Request::Reload,
                Ok(Command::Stop) => return Request::Stop,
            },
            Message::State => self.on_state_frame(clock, frame.data),
            Message::ObstacleSet | Message::ObstacleMove | Message::ObstacleRemove => {
                self.on_obstacle_frame(clock, message, frame.data)
            }
            Message::Velocity | Message::Status => {
                self.bad_frame(FrameError::WrongDirection { message })
            }
        }
        Request::Continue
    }

    /// An obstacle frame: a bad one is counted; a completed (or abandoned)
    /// message's result goes into STATUS, sent at once.
    fn on_obstacle_frame<K: Clock>(&mut self, clock: &mut K, message: Message, data: &[u8]) {
        let outcome = match self.obstacles.on_frame(message, data, clock.now_ns()) {
            Err(e) => return self.bad_frame(e),
            Ok(o) => o,
        };
        if let Some(id) = outcome.abandoned {
            self.obstacle_result(ObstacleResult::Incomplete, id);
        }
        if let Some((result, id)) = outcome.done {
            self.obstacle_result(result, id);
        }
    }

    fn obstacle_result(&mut self, result: ObstacleResult, id: u8) {
        if result != ObstacleResult::Ok {
            bump(&mut self.report.counters.obstacle_refused, 1);
        }
        self.report.obstacles = self.obstacles.status(result, id);
        self.queue_status();
    }

    fn on_state_frame<K: Clock>(&mut self, clock: &mut K, data: &[u8]) {
        let Some((_, layout, _)) = self.policy.as_ref() else {
            return; // no model: states are not ours to judge
        };
        let layout = *layout;
        let outcome = match self.assembler.push(&layout, data) {
            Err(e) => return self.bad_frame(e),
            Ok(o) => o,
        };
        if outcome.abandoned {
            bump(&mut self.report.counters.incomplete_vectors, 1);
        }
        if outcome.complete.is_some() {
            self.pending_since_ns = None;
        } else if outcome.abandoned || self.pending_since_ns.is_none() {
            self.pending_since_ns = Some(clock.now_ns());
        }
        if let Some(seq) = outcome.complete {
            let gaps = self.seqs.observe(seq);
            bump(&mut self.report.counters.sequence_gaps, gaps);
            self.on_state(seq, &layout);
        }
    }

    /// Checks a complete state and keeps it to answer; if
    /// [`ANSWERS_PER_PERIOD`] are already waiting, the oldest of them is
    /// dropped and counted (the newest states win).
    fn on_state(&mut self, seq: u8, layout: &Layout) {
        let Some((policy, _, _)) = self.policy.as_ref() else {
            return;
        };
        let x = self.assembler.values(layout);
        let counters = &mut self.report.counters;
        let valid = match policy.check(x) {
            Check::NonFinite => return bump(&mut counters.non_finite_input, 1),
            Check::OutOfBounds => return bump(&mut counters.out_of_bounds_input, 1),
            Check::NotARotation { non_finite: true } => {
                bump(&mut counters.non_finite_input, 1);
                false
            }
            Check::NotARotation { non_finite: false } => {
                bump(&mut counters.out_of_bounds_input, 1);
                false
            }
            Check::Accepted => true,
        };
        if self.to_answer.push(seq, x, valid) {
            bump(&mut self.report.counters.overload_dropped, 1);
        }
    }

    /// Answers the oldest waiting state, if any (`v = f(x)`, or zero under
    /// a commanded hold or for a pose whose quaternion is not a
    /// rotation), and returns whether it did. The loop calls it
    /// until it returns `false` once its receive queue is drained (or its
    /// frame budget spent), sending after each answer.
    pub fn answer_next<K: Clock>(&mut self, clock: &mut K) -> bool {
        let Some(slot) = self.to_answer.pop() else {
            return false;
        };
        let (seq, valid) = (self.to_answer.seq[slot], self.to_answer.valid[slot]);
        let Some((policy, layout, out)) = self.policy.as_mut() else {
            return false;
        };
        let (dim, out_dim) = (layout.dim(), out.dim());
        let mut v = [0.0f32; MAX_VECTOR_DIM];
        let start = clock.now_ns();
        // A rejected pose is answered with zeros and is no valid state for
        // the timeout.
        if valid && !self.commanded_hold {
            let x = &self.to_answer.x[slot][..dim];
            policy.velocity(x, &mut v[..out_dim]);
            self.obstacles.modulate(x, &mut v[..out_dim]);
            // A robot is never sent a NaN or infinite velocity: an answer
            // the arithmetic overflowed is a zero one, and counted.
            if v[..out_dim].iter().any(|c| !c.is_finite()) {
                v[..out_dim].fill(0.0);
                let n = &mut self.report.counters.non_finite_output;
                *n = n.saturating_add(1);
            }
            let ns = clock.now_ns().saturating_sub(start);
            self.stats.record(ns);
            let us = (ns / 1000).min(u16::MAX as u64) as u16;
            self.report.compute_us_last = us;
            self.report.compute_us_max = self.report.compute_us_max.max(us);
        }
        if valid {
            self.last_valid_ns = Some(start);
            if self.stale {
                self.stale = false;
                if !self.commanded_hold {
                    self.set_state(ControllerState::Running, FaultCode::NONE);
                }
            }
        }
        self.last_seq = seq;
        self.queue_velocity(seq, &v[..out_dim]);
        true
    }

    /// Time-driven work: the input timeout, the expiry of an old
    /// incomplete state and the heartbeat.
    ///
    /// The timeout holds the robot but keeps a pending incomplete state:
    /// when its missing parts arrive (the host paused inside a state), it
    /// is answered and the controller runs again. Only a state older than
    /// [`PARTIAL_EXPIRY_TIMEOUTS`] timeouts is dropped.
    pub fn tick(&mut self, now_ns: u64) {
        let expiry = self.cfg.timeout_ns.saturating_mul(PARTIAL_EXPIRY_TIMEOUTS);
        if self
            .pending_since_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > expiry)
        {
            self.pending_since_ns = None;
            if self.assembler.abandon() {
                bump(&mut self.report.counters.incomplete_vectors, 1);
            }
        }
        if let Some(id) = self.obstacles.expire(now_ns, expiry) {
            self.obstacle_result(ObstacleResult::Incomplete, id);
        }
        let timed_out = self
            .last_valid_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > self.cfg.timeout_ns);
        if self.policy.is_some() && !self.commanded_hold && !self.stale && timed_out {
            self.stale = true;
            bump(&mut self.report.counters.stale_input, 1);
            let zero = [0.0f32; MAX_VECTOR_DIM];
            let dim = self.policy.as_ref().map_or(0, |(p, _, _)| p.out_dim());
            self.queue_velocity(self.last_seq, &zero[..dim]);
            self.set_state(ControllerState::Holding, FaultCode::HOLD_STALE);
        }
        if now_ns >= self.next_status_ns {
            self.queue_status();
            self.next_status_ns = now_ns + self.cfg.status_period_ns;
        }
    }
}
