//! Alg. 1 as it runs on hardware (paper Sec. VII): the filter works on its own thread beside
//! the robot. While the current head executes, the policy proposes the next plan from the
//! state predicted at the head's end and the filter certifies it; the answer must be there
//! when the head ends. If it is late, the stored backup plan (certified from that very state
//! when the current head was accepted) continues and the late answer is dropped, so latency
//! can cost progress but never safety.

use crate::{EpisodeEnd, Plant, Policy, RailFilter, SafetyModel};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// What the real-time loop measured.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RealtimeStats {
    /// Heads decided in time (passed or replaced by the backup by the filter's own verdict).
    pub on_time: usize,
    /// Chunks that ran from the stored backup plan because the answer was late.
    pub late: usize,
    /// Time from a request to the filter's answer (policy + filter), per answer.
    pub latency: Vec<Duration>,
}

/// What one chunk was.
pub struct Chunk<'a, A> {
    pub index: usize,
    /// The filter's answer was late: `actions` are the stored backup plan's.
    pub late: bool,
    pub actions: &'a [A],
}

/// Who decided a request: the filter committing in time, or the robot's loop declaring it late.
const OPEN: u8 = 0;
const COMMITTED: u8 = 1;
const LATE: u8 = 2;

struct Request<S, A> {
    /// The state now and the head that is about to run from it.
    state: S,
    head: Vec<A>,
    /// States at the start of each chunk that ran from the backup plan since the last
    /// answer (the filter drains its stored backup plan by as many).
    drained: Vec<S>,
    /// OPEN until the filter commits its answer (COMMITTED) or the loop, at the end of the
    /// head, finds no answer and declares it LATE; whoever swaps first decides, so both
    /// sides always agree on what ran.
    decided: Arc<AtomicU8>,
}

struct Answer<A> {
    /// `None`: late.
    actions: Option<Vec<A>>,
    /// The stored backup plan after this answer, and the action that holds at its end.
    backup: Vec<A>,
    rest: A,
    latency: Duration,
}

/// One episode with the filter on its own thread, paced in real time: one action per
/// `period` (the policy's dt). `on_chunk` sees every chunk before it runs. The first head is
/// decided before the clock starts (the robot is at rest until then). Gives back the policy
/// and the filter (their telemetry) with the outcome.
pub fn run_episode_realtime<P, Pol, M, F>(
    plant: &mut P,
    policy: Pol,
    filter: RailFilter<M>,
    period: Duration,
    mut on_chunk: F,
) -> (EpisodeEnd, RealtimeStats, Pol, RailFilter<M>)
where
    P: Plant,
    P::State: Send,
    P::Action: Send,
    Pol: Policy<P::State, Action = P::Action> + Send,
    M: SafetyModel<State = P::State, Action = P::Action> + Send,
    F: FnMut(&mut P, &Chunk<'_, P::Action>),
{
    let ta = filter.action_horizon();
    let (req_tx, req_rx) = mpsc::channel::<Request<P::State, P::Action>>();
    let (ans_tx, ans_rx) = mpsc::channel::<Answer<P::Action>>();
    std::thread::scope(|scope| {
        let worker = scope.spawn(move || {
            let (mut policy, mut filter) = (policy, filter);
            for req in req_rx {
                let t0 = Instant::now();
                for s in &req.drained {
                    filter.continue_backup(s);
                }
                // The state at the end of the running head, as the filter's model predicts
                // it; the policy observes the states the head passes on its way.
                let states = filter.model.predict(&req.state, &req.head);
                let end = states.last().cloned().unwrap_or_else(|| req.state.clone());
                if !req.head.is_empty() {
                    policy.observe(&req.state);
                    for x in states.iter().take(req.head.len() - 1) {
                        policy.observe(x);
                    }
                }
                let plan = policy.propose(&end);
                let decided = &req.decided;
                let may_commit = || {
                    decided
                        .compare_exchange(OPEN, COMMITTED, Ordering::AcqRel, Ordering::Acquire)
                        .is_ok()
                };
                let actions = filter.filter_if(&end, &plan, Vec::new, may_commit);
                let from = match &actions {
                    Some(a) => filter.model.predict(&end, a).pop().unwrap_or(end),
                    None => end,
                };
                let backup = filter.backup_left().to_vec();
                let last = filter.model.predict(&from, &backup).pop().unwrap_or(from);
                let rest = filter.model.rest_action(&last);
                let answer = Answer {
                    actions,
                    backup,
                    rest,
                    latency: t0.elapsed(),
                };
                if ans_tx.send(answer).is_err() {
                    break;
                }
            }
            (policy, filter)
        });
        let mut stats = RealtimeStats::default();
        // The first head, decided at rest before the clock starts.
        let first = {
            let req = Request {
                state: plant.state(),
                head: Vec::new(),
                drained: Vec::new(),
                decided: Arc::new(AtomicU8::new(OPEN)),
            };
            req_tx.send(req).expect("the filter thread is running");
            ans_rx.recv().expect("the filter thread answers")
        };
        stats.latency.push(first.latency);
        stats.on_time += 1;
        let mut current = first.actions.expect("nothing declares the first head late");
        let (mut backup, mut rest) = (first.backup, first.rest);
        // The request in flight: its flag and whether it was sent at the start of this chunk.
        let mut pending: Option<Arc<AtomicU8>> = None;
        let (mut drained, mut late_chunk) = (Vec::new(), false);
        let mut index = 0;
        let mut tick = Instant::now();
        let end = 'episode: loop {
            let mut for_this_chunk = false;
            if pending.is_none() {
                let decided = Arc::new(AtomicU8::new(OPEN));
                let req = Request {
                    state: plant.state(),
                    head: current.clone(),
                    drained: std::mem::take(&mut drained),
                    decided: decided.clone(),
                };
                req_tx.send(req).expect("the filter thread is running");
                (pending, for_this_chunk) = (Some(decided), true);
            }
            on_chunk(
                plant,
                &Chunk {
                    index,
                    late: late_chunk,
                    actions: &current,
                },
            );
            index += 1;
            for u in &current {
                if plant.apply(u) {
                    break 'episode EpisodeEnd::Done;
                }
                tick += period;
                if let Some(wait) = tick.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            // The head has run. An answer to a request sent for it is used if the filter
            // committed it before the loop declared it late; any other answer is stale.
            let decided = pending.clone().expect("a request is in flight");
            let in_time = for_this_chunk
                && decided
                    .compare_exchange(OPEN, LATE, Ordering::AcqRel, Ordering::Acquire)
                    .is_err();
            let answer = if in_time {
                // Committed: the answer is on its way, if not here already.
                Some(ans_rx.recv().expect("the filter thread answers"))
            } else {
                ans_rx.try_recv().ok()
            };
            if let Some(a) = &answer {
                stats.latency.push(a.latency);
                pending = None;
            }
            match answer.filter(|_| in_time) {
                Some(a) => {
                    stats.on_time += 1;
                    late_chunk = false;
                    current = a.actions.expect("a committed answer has actions");
                    (backup, rest) = (a.backup, a.rest);
                }
                None => {
                    stats.late += 1;
                    late_chunk = true;
                    drained.push(plant.state());
                    let n = ta.min(backup.len());
                    current = backup.drain(..n).collect();
                    current.resize(ta, rest.clone());
                }
            }
        };
        // A request may still be in flight for a head that will never run: declared late,
        // so the filter does not record it as a decision (unless it committed already).
        if let Some(d) = &pending {
            let _ = d.compare_exchange(OPEN, LATE, Ordering::AcqRel, Ordering::Acquire);
        }
        drop(req_tx);
        // Its answer is dropped with the channel.
        drop(ans_rx);
        let (policy, filter) = worker.join().expect("the filter thread does not panic");
        (end, stats, policy, filter)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_cart::{Cart, Track};
    use crate::Refusal;
    use std::sync::atomic::AtomicUsize;

    /// The crate's cart. With `late`, every head verification after the first waits until
    /// the robot has applied an action past the end of the head that was running when it
    /// started: its answer is late by construction, whatever the machine's speed (it gives
    /// up waiting after 2 s).
    struct LateCart {
        late: bool,
        applied: Arc<AtomicUsize>,
        verified: AtomicUsize,
    }
    impl SafetyModel for LateCart {
        type State = (f64, f64);
        type Action = f64;
        fn predict(&self, s: &(f64, f64), a: &[f64]) -> Vec<(f64, f64)> {
            Cart.predict(s, a)
        }
        fn verify_head(&self, s: &(f64, f64), head: &[f64]) -> Result<(), Refusal> {
            let k0 = self.applied.load(Ordering::SeqCst);
            if self.late && self.verified.fetch_add(1, Ordering::SeqCst) > 0 {
                let t0 = Instant::now();
                while self.applied.load(Ordering::SeqCst) < k0 + 3 && t0.elapsed() < Duration::from_secs(2) {
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
            Cart.verify_head(s, head)
        }
        fn backup(&mut self, s: &(f64, f64), r: &[f64]) -> Option<Vec<f64>> {
            let mut cart = Cart;
            cart.backup(s, r)
        }
        fn rest_action(&self, s: &(f64, f64)) -> f64 {
            Cart.rest_action(s)
        }
        fn is_stopped(&self, s: &(f64, f64)) -> bool {
            Cart.is_stopped(s)
        }
    }

    struct Steady(f64);
    impl Policy<(f64, f64)> for Steady {
        type Action = f64;
        fn propose(&mut self, _s: &(f64, f64)) -> Vec<f64> {
            vec![self.0; 4]
        }
    }

    fn run(late: bool, speed: f64) -> (Track, RealtimeStats, crate::Telemetry) {
        let mut t = Track::new(40);
        let cart = LateCart {
            late,
            applied: t.applied.clone(),
            verified: AtomicUsize::new(0),
        };
        let f = RailFilter::new(cart, 2, &t.s).unwrap();
        let mut late_chunks = 0;
        let (end, stats, _, f) = run_episode_realtime(&mut t, Steady(speed), f, Duration::from_millis(1), |_, c| {
            late_chunks += usize::from(c.late);
            assert_eq!(c.actions.len(), 2);
        });
        assert_eq!(end, EpisodeEnd::Done);
        assert_eq!(late_chunks, stats.late);
        // 40 steps in chunks of 2: the first head before the clock, then one answer per boundary.
        assert_eq!(stats.on_time + stats.late, 20);
        (t, stats, f.telemetry().clone())
    }

    /// Whether answers come in time depends on the machine; safety does not.
    #[test]
    fn the_wall_holds_in_real_time() {
        let (t, stats, tel) = run(false, 2.0);
        assert_eq!(t.past_wall, 0, "{stats:?} {tel:?}");
        assert!(t.s.0 <= 10.0);
    }

    #[test]
    fn a_late_filter_costs_progress_never_safety() {
        // Every answer after the first is late: the first head (2 x 0.5 m) and its backup
        // (0.25 m, then rest) are all that ever run.
        let (t, stats, tel) = run(true, 0.5);
        assert_eq!(t.past_wall, 0);
        assert_eq!((stats.on_time, stats.late), (1, 19), "{stats:?}");
        assert_eq!(t.s, (1.25, 0.0));
        // The filter drained its backup plan for each late chunk whose start it was told.
        assert!(tel.late > 0 && tel.late <= stats.late, "{tel:?}");
        // At full speed towards the wall: still never past it.
        let (t, _, _) = run(true, 2.0);
        assert_eq!(t.past_wall, 0);
        assert_eq!(t.s, (5.0, 0.0));
    }
}
