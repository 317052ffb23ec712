//! The launcher's fault policy as a pure function: what it observed -> what it does.
//!
//! The launcher's loop only gathers [`Observed`] (which processes ended, the newest packet
//! header of each agent, the time, a stop request) and carries out the [`Action`]s that
//! [`Policy::decide`] returns (start, kill, stop everything). Every branch of the policy
//! (injected kills, deaths, stuck agents, the leader lost, restart or abandon, the end of the
//! run) lives here and is tested without processes.

use agents::scenario::FaultPolicy;

/// A SIGKILL the launcher sends to one agent's process at a time after t0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InjectedKill {
    pub agent: usize,
    /// When, ns after t0.
    pub at_ns: i64,
}

/// Time a restarted agent gets to start before its first release, ns.
pub const RESTART_LEAD_NS: i64 = 400_000_000;

/// How long the launcher waits after the planned end before it stops the agents, ns.
const END_GRACE_NS: i64 = 5_000_000_000;

/// How long agents get to stop on SIGTERM before they are killed, ns.
const TERM_GRACE_NS: i64 = 3_000_000_000;

/// After the leader is lost and its followers coasted, how long before the run ends, ns.
const LEADER_LOST_GRACE_NS: i64 = 500_000_000;

/// A fresh process is not judged stuck before this, on top of the restart lead, ns.
const STUCK_START_GRACE_NS: i64 = 1_000_000_000;

/// A gap between two of the launcher's looks (10 ms apart) longer than this is a stall of
/// the launcher itself ([`Observed::stalled`]).
pub const LAUNCHER_STALL_NS: i64 = 100_000_000;

/// What does not change during a run.
#[derive(Clone, Debug, PartialEq)]
pub struct Policy {
    pub on_fault: FaultPolicy,
    pub max_restarts: u32,
    pub restart_backoff_ns: i64,
    /// Restart the leader like any other agent (where the model can resume it). Off by
    /// default: the leader is not restarted, its followers coast and stop safely, the run ends.
    pub restart_leader: bool,
    /// The leader's agent index.
    pub leader: usize,
    /// The run's t0, CLOCK_MONOTONIC ns.
    pub t0_ns: i64,
    pub duration_ns: i64,
    pub period_ns: i64,
    /// Per agent, its sample offset eps_i, ns.
    pub offsets_ns: Vec<i64>,
    /// Per agent, how long it may publish nothing before it counts as stuck, ns.
    pub stuck_after_ns: Vec<i64>,
    /// After the leader is lost, how long its followers may coast on its packets, ns.
    pub coast_ns: i64,
    /// Agents to kill on purpose, in any order.
    pub kills: Vec<InjectedKill>,
}

/// What became of an agent's process since the last look.
#[derive(Clone, Debug, PartialEq)]
pub enum Process {
    /// Alive, started at this monotonic instant.
    Running { started_ns: i64 },
    /// Reaped in this look: ended with success or not, as the OS said.
    Ended { success: bool, status: String },
    /// No process (not started here, finished, abandoned, or waiting for a restart).
    Absent,
}

/// What the launcher saw of one agent at one look.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSeen {
    pub process: Process,
    /// The sample instant of the newest packet header seen from it, ns since t0.
    pub last_sample_ns: Option<i64>,
}

/// What the launcher saw at one look.
#[derive(Clone, Debug, PartialEq)]
pub struct Observed {
    /// CLOCK_MONOTONIC ns.
    pub now_ns: i64,
    /// SIGINT, SIGTERM or SIGHUP asked the run to stop.
    pub stop_requested: bool,
    pub agents: Vec<AgentSeen>,
    /// The launcher itself was stalled before this look (the gap since its previous one
    /// passed [`LAUNCHER_STALL_NS`]), most often with the whole (virtual) machine: its
    /// agents were stalled too, so their silence over it says nothing, and none is judged
    /// stuck until each had a whole window to publish again.
    pub stalled: bool,
}

/// A fault the policy saw or caused, for the run's events.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// An agent's process ended with a failure.
    Died { status: String },
    /// Alive but silent for `silent_ns`: killed.
    Stuck { silent_ns: i64 },
    /// The leader is gone and is not restarted: the run ends after its followers coasted.
    LeaderLost,
    /// Restart `restart` of `max`, resuming at sample `start_k`.
    Restarted {
        restart: u32,
        max: u32,
        start_k: u64,
    },
    /// Left out for good.
    Abandoned { why: AbandonReason },
}

/// Why an agent is abandoned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AbandonReason {
    /// `executor.on_fault = "abandon"`.
    Policy,
    /// Every allowed restart is used.
    RestartsUsed { used: u32, max: u32 },
}

impl Fault {
    /// The `kind` of the run's fault events (`faults.json`, `events.csv`).
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::Died { .. } => "died",
            Fault::Stuck { .. } => "stuck",
            Fault::LeaderLost => "leader_lost",
            Fault::Restarted { .. } => "restarted",
            Fault::Abandoned { .. } => "abandoned",
        }
    }
}

/// What the launcher does.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Send SIGKILL on purpose (fault injection).
    Inject(InjectedKill),
    /// Kill a stuck agent's process and reap it.
    KillStuck { agent: usize },
    /// Record a fault event.
    Record { agent: usize, fault: Fault },
    /// Start the agent again, resuming at sample `start_k`.
    Restart { agent: usize, start_k: u64 },
    /// Ask every agent to stop (SIGTERM).
    TerminateAll,
    /// Kill every agent still alive (SIGKILL).
    KillAll,
}

/// What the policy remembers between looks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Book {
    pub restarts: Vec<u32>,
    /// Per agent, the monotonic instant of a pending restart.
    pub restart_at: Vec<Option<i64>>,
    pub abandoned: Vec<bool>,
    pub leader_lost_at: Option<i64>,
    /// SIGTERM was sent to every agent: the run is ending.
    pub terminating: bool,
    /// The run was stopped by a signal.
    pub interrupted: bool,
    /// When the stop request was first seen, CLOCK_MONOTONIC ns.
    pub stopped_at_ns: Option<i64>,
    kill_all_at: Option<i64>,
    /// Injected kills already sent (indices into the policy's kills, by time).
    injected: usize,
    /// No agent is judged stuck before this instant (after a stall of the launcher).
    judge_stuck_from_ns: i64,
}

impl Book {
    pub fn new(agents: usize) -> Book {
        Book {
            restarts: vec![0; agents],
            restart_at: vec![None; agents],
            abandoned: vec![false; agents],
            ..Book::default()
        }
    }

    /// A restart is still to come for some agent.
    pub fn restart_pending(&self) -> bool {
        self.restart_at.iter().any(Option::is_some)
    }
}

impl Policy {
    /// The injected kills in time order.
    fn kills_by_time(&self) -> Vec<InjectedKill> {
        let mut kills = self.kills.clone();
        kills.sort_by_key(|k| k.at_ns);
        kills
    }

    /// One look: from what was observed to what to do, updating the policy's memory.
    pub fn decide(&self, book: &mut Book, seen: &Observed) -> Vec<Action> {
        let mut actions = Vec::new();
        if seen.stalled {
            let window = self.stuck_after_ns.iter().copied().max().unwrap_or(0);
            book.judge_stuck_from_ns = seen.now_ns + window;
        }
        self.end_of_run(book, seen, &mut actions);
        self.injections(book, seen.now_ns, &mut actions);
        for (agent, a) in seen.agents.iter().enumerate() {
            if let Some(fault) = self.fault_of(book, seen.now_ns, agent, a) {
                if let Fault::Stuck { .. } = fault {
                    actions.push(Action::KillStuck { agent });
                }
                actions.push(Action::Record { agent, fault });
                self.after_fault(book, seen.now_ns, agent, &mut actions);
            }
        }
        self.restarts_due(book, seen.now_ns, &mut actions);
        actions
    }

    /// Stop everything on a signal, when the leader's followers are done coasting, or
    /// well after the planned end; kill what has not stopped after the grace period.
    fn end_of_run(&self, book: &mut Book, seen: &Observed, actions: &mut Vec<Action>) {
        let now = seen.now_ns;
        if seen.stop_requested && !book.interrupted {
            book.interrupted = true;
            book.stopped_at_ns = Some(now);
        }
        let leader_done = book
            .leader_lost_at
            .is_some_and(|t| now > t + self.coast_ns + LEADER_LOST_GRACE_NS);
        let past_end = now > self.t0_ns + self.duration_ns + END_GRACE_NS;
        if (book.interrupted || leader_done || past_end) && !book.terminating {
            book.terminating = true;
            book.kill_all_at = Some(now + TERM_GRACE_NS);
            actions.push(Action::TerminateAll);
        }
        if book.kill_all_at.is_some_and(|at| now > at) {
            actions.push(Action::KillAll);
        }
    }

    /// Injected kills that are due, unless the run is ending.
    fn injections(&self, book: &mut Book, now: i64, actions: &mut Vec<Action>) {
        let kills = self.kills_by_time();
        while !book.terminating
            && let Some(k) = kills.get(book.injected)
            && now >= self.t0_ns + k.at_ns
        {
            actions.push(Action::Inject(*k));
            book.injected += 1;
        }
    }

    /// The fault this look shows for one agent, if any: a failed exit, or alive but
    /// silent for longer than its window while the run is on.
    fn fault_of(&self, book: &Book, now: i64, agent: usize, a: &AgentSeen) -> Option<Fault> {
        match &a.process {
            Process::Ended { success, status } => {
                (!success && !book.terminating).then(|| Fault::Died {
                    status: status.clone(),
                })
            }
            Process::Running { started_ns } => {
                let running =
                    now >= self.t0_ns && now < self.t0_ns + self.duration_ns && !book.terminating;
                let settled = now - started_ns > RESTART_LEAD_NS + STUCK_START_GRACE_NS
                    && now >= book.judge_stuck_from_ns;
                if !(running && settled) {
                    return None;
                }
                let last = a
                    .last_sample_ns
                    .unwrap_or_else(|| (*started_ns).max(self.t0_ns) - self.t0_ns);
                let silent_ns = now - self.t0_ns - last;
                (silent_ns > self.stuck_after_ns[agent]).then_some(Fault::Stuck { silent_ns })
            }
            Process::Absent => None,
        }
    }

    /// After a death or a stuck kill: the leader lost, a restart planned, or abandoned.
    fn after_fault(&self, book: &mut Book, now: i64, agent: usize, actions: &mut Vec<Action>) {
        let is_leader = agent == self.leader;
        let may_restart = self.on_fault == FaultPolicy::Restart
            && book.restarts[agent] < self.max_restarts
            && !book.terminating
            && (!is_leader || self.restart_leader);
        if may_restart {
            book.restart_at[agent] = Some(now + self.restart_backoff_ns);
            return;
        }
        book.abandoned[agent] = true;
        if is_leader {
            book.leader_lost_at.get_or_insert(now);
            actions.push(Action::Record {
                agent,
                fault: Fault::LeaderLost,
            });
            return;
        }
        let why = if self.on_fault == FaultPolicy::Abandon {
            AbandonReason::Policy
        } else {
            AbandonReason::RestartsUsed {
                used: book.restarts[agent],
                max: self.max_restarts,
            }
        };
        actions.push(Action::Record {
            agent,
            fault: Fault::Abandoned { why },
        });
    }

    /// Restarts whose backoff is over, on the sample grid far enough ahead to start.
    fn restarts_due(&self, book: &mut Book, now: i64, actions: &mut Vec<Action>) {
        for agent in 0..book.restart_at.len() {
            let Some(at) = book.restart_at[agent] else {
                continue;
            };
            if now < at || book.terminating {
                continue;
            }
            book.restart_at[agent] = None;
            let offset = self.offsets_ns[agent];
            let first = (now + RESTART_LEAD_NS - self.t0_ns - offset).max(0);
            let start_k = ((first + self.period_ns - 1) / self.period_ns) as u64;
            if start_k as i64 * self.period_ns + offset >= self.duration_ns {
                continue;
            }
            book.restarts[agent] += 1;
            actions.push(Action::Restart { agent, start_k });
            actions.push(Action::Record {
                agent,
                fault: Fault::Restarted {
                    restart: book.restarts[agent],
                    max: self.max_restarts,
                    start_k,
                },
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: i64 = 20_000_000;
    const T0: i64 = 10_000_000_000;
    const S: i64 = 1_000_000_000;

    fn policy(n: usize) -> Policy {
        Policy {
            on_fault: FaultPolicy::Restart,
            max_restarts: 2,
            restart_backoff_ns: 200_000_000,
            restart_leader: false,
            leader: 0,
            t0_ns: T0,
            duration_ns: 20 * S,
            period_ns: T,
            offsets_ns: (0..n as i64).map(|i| i * 5_000_000).collect(),
            stuck_after_ns: vec![400_000_000; n],
            coast_ns: 200_000_000,
            kills: Vec::new(),
        }
    }

    fn running(started_ns: i64, last_s: f64) -> AgentSeen {
        AgentSeen {
            process: Process::Running { started_ns },
            last_sample_ns: Some((last_s * 1e9) as i64),
        }
    }

    fn ended(success: bool) -> AgentSeen {
        AgentSeen {
            process: Process::Ended {
                success,
                status: if success { "exit 0" } else { "signal 9" }.into(),
            },
            last_sample_ns: Some(0),
        }
    }

    fn look(now_s: f64, agents: Vec<AgentSeen>) -> Observed {
        Observed {
            now_ns: T0 + (now_s * 1e9) as i64,
            stop_requested: false,
            agents,
            stalled: false,
        }
    }

    fn records(actions: &[Action]) -> Vec<(usize, &'static str)> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Record { agent, fault } => Some((*agent, fault.kind())),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn healthy_agents_need_nothing() {
        let p = policy(3);
        let mut book = Book::new(3);
        let seen = look(5.0, vec![running(T0 - S, 4.99); 3]);
        assert!(p.decide(&mut book, &seen).is_empty());
        assert_eq!(book, Book::new(3));
    }

    #[test]
    fn a_dead_follower_is_restarted_on_the_grid_after_the_backoff() {
        let p = policy(3);
        let mut book = Book::new(3);
        let mut agents = vec![running(T0 - S, 4.99); 3];
        agents[1] = ended(false);
        let a = p.decide(&mut book, &look(5.0, agents));
        assert_eq!(records(&a), vec![(1, "died")]);
        assert!(book.restart_pending());
        // Before the backoff nothing happens; after it, a restart on agent 1's grid.
        let mut agents = vec![running(T0 - S, 5.09); 3];
        agents[1].process = Process::Absent;
        assert!(p.decide(&mut book, &look(5.1, agents.clone())).is_empty());
        let a = p.decide(&mut book, &look(5.25, agents));
        let Some(Action::Restart { agent: 1, start_k }) = a.first().cloned() else {
            panic!("no restart: {a:?}");
        };
        // At least the restart lead ahead, on agent 1's grid kT + eps_1.
        let first_ns = start_k as i64 * T + p.offsets_ns[1];
        assert!(first_ns >= (5.25 * 1e9) as i64 + RESTART_LEAD_NS);
        assert!(first_ns - T < (5.25 * 1e9) as i64 + RESTART_LEAD_NS);
        assert_eq!(records(&a), vec![(1, "restarted")]);
        assert_eq!(book.restarts[1], 1);
        assert!(!book.restart_pending());
    }

    #[test]
    fn a_follower_is_abandoned_when_its_restarts_are_used_or_the_policy_says_so() {
        let mut p = policy(2);
        let mut book = Book::new(2);
        book.restarts[1] = 2;
        let a = p.decide(&mut book, &look(5.0, vec![running(T0, 4.99), ended(false)]));
        assert_eq!(records(&a), vec![(1, "died"), (1, "abandoned")]);
        assert!(a.contains(&Action::Record {
            agent: 1,
            fault: Fault::Abandoned {
                why: AbandonReason::RestartsUsed { used: 2, max: 2 }
            }
        }));
        assert!(book.abandoned[1] && !book.restart_pending());

        p.on_fault = FaultPolicy::Abandon;
        let mut book = Book::new(2);
        let a = p.decide(&mut book, &look(5.0, vec![running(T0, 4.99), ended(false)]));
        assert!(a.contains(&Action::Record {
            agent: 1,
            fault: Fault::Abandoned {
                why: AbandonReason::Policy
            }
        }));
    }

    #[test]
    fn the_lost_leader_ends_the_run_after_its_followers_coast() {
        let p = policy(2);
        let mut book = Book::new(2);
        let a = p.decide(&mut book, &look(5.0, vec![ended(false), running(T0, 4.99)]));
        assert_eq!(records(&a), vec![(0, "died"), (0, "leader_lost")]);
        assert!(!book.restart_pending() && book.abandoned[0]);
        // Followers coast; only after coast + grace does the run end.
        let follower = |t| {
            vec![
                AgentSeen {
                    process: Process::Absent,
                    last_sample_ns: None,
                },
                running(T0, t),
            ]
        };
        assert!(p.decide(&mut book, &look(5.5, follower(5.49))).is_empty());
        let a = p.decide(&mut book, &look(5.8, follower(5.79)));
        assert_eq!(a, vec![Action::TerminateAll]);
    }

    #[test]
    fn the_leader_is_restarted_when_the_policy_allows_it() {
        let mut p = policy(2);
        p.restart_leader = true;
        let mut book = Book::new(2);
        let a = p.decide(&mut book, &look(5.0, vec![ended(false), running(T0, 4.99)]));
        assert_eq!(records(&a), vec![(0, "died")]);
        assert!(book.restart_pending() && book.leader_lost_at.is_none());
    }

    #[test]
    fn no_agent_is_stuck_over_a_stall_of_the_launcher_itself() {
        let p = policy(2);
        let mut book = Book::new(2);
        assert!(
            p.decide(
                &mut book,
                &look(4.0, vec![running(T0, 3.99), running(T0, 3.99)])
            )
            .is_empty()
        );
        // The whole box stalled for 950 ms: both agents look silent for it, but they were
        // stalled too; they get a window to publish again.
        let after_stall = Observed {
            stalled: true,
            ..look(4.95, vec![running(T0, 3.99), running(T0, 3.99)])
        };
        assert!(p.decide(&mut book, &after_stall).is_empty());
        // Agent 0 publishes again; agent 1 stays silent past its window from the stall's end.
        let later = vec![running(T0, 5.3), running(T0, 3.99)];
        let mut t = 4.95;
        let mut actions = Vec::new();
        while actions.is_empty() && t < 6.0 {
            t += 0.01;
            actions = p.decide(&mut book, &look(t, later.clone()));
        }
        assert_eq!(records(&actions), vec![(1, "stuck")], "at t = {t}");
        assert!(
            t >= 4.95 + 0.4 - 1e-9,
            "judged {t} s, within the window after the stall"
        );
    }

    #[test]
    fn a_silent_agent_is_stuck_only_while_the_run_is_on_and_after_its_start() {
        let p = policy(2);
        let mut book = Book::new(2);
        // Silent 0.5 s > 0.4 s window: stuck, killed, then handled like a death.
        let a = p.decide(
            &mut book,
            &look(5.0, vec![running(T0, 4.99), running(T0, 4.5)]),
        );
        assert_eq!(a[0], Action::KillStuck { agent: 1 });
        assert_eq!(records(&a), vec![(1, "stuck")]);
        assert!(book.restart_at[1].is_some());
        // Freshly (re)started: not judged yet, however silent.
        let mut book = Book::new(2);
        let fresh = T0 + 4 * S;
        let a = p.decide(
            &mut book,
            &look(5.0, vec![running(T0, 4.99), running(fresh, 0.0)]),
        );
        assert!(a.is_empty(), "{a:?}");
        // Before t0 and after the planned end nobody is stuck.
        let a = p.decide(
            &mut book,
            &look(20.5, vec![running(T0, 4.0), running(T0, 4.0)]),
        );
        assert!(a.is_empty(), "{a:?}");
    }

    #[test]
    fn an_agent_that_never_published_counts_from_its_start() {
        let p = policy(2);
        let mut book = Book::new(2);
        let never = AgentSeen {
            process: Process::Running { started_ns: T0 - S },
            last_sample_ns: None,
        };
        // Silent since t0 (it started before): not judged while it settles, then stuck.
        assert!(
            p.decide(
                &mut book,
                &look(0.3, vec![running(T0, 0.29), never.clone()])
            )
            .is_empty()
        );
        let a = p.decide(&mut book, &look(1.5, vec![running(T0, 1.49), never]));
        assert_eq!(records(&a), vec![(1, "stuck")]);
    }

    #[test]
    fn a_stop_request_terminates_then_kills_and_ends_are_no_faults() {
        let p = policy(2);
        let mut book = Book::new(2);
        let mut seen = look(5.0, vec![running(T0, 4.99); 2]);
        seen.stop_requested = true;
        assert_eq!(p.decide(&mut book, &seen), vec![Action::TerminateAll]);
        assert!(book.interrupted && book.terminating);
        assert_eq!(book.stopped_at_ns, Some(seen.now_ns));
        // Agents ending on SIGTERM (even with a failure status) are not faults.
        let a = p.decide(&mut book, &look(5.5, vec![ended(false), ended(true)]));
        assert!(a.is_empty(), "{a:?}");
        // Still alive after the grace period: killed.
        let a = p.decide(&mut book, &look(8.1, vec![running(T0, 4.99); 2]));
        assert_eq!(a, vec![Action::KillAll]);
    }

    #[test]
    fn the_run_ends_well_after_its_planned_end() {
        let p = policy(1);
        let mut book = Book::new(1);
        assert!(
            p.decide(&mut book, &look(24.9, vec![running(T0, 19.99)]))
                .is_empty()
        );
        assert_eq!(
            p.decide(&mut book, &look(25.1, vec![running(T0, 19.99)])),
            vec![Action::TerminateAll]
        );
    }

    #[test]
    fn injected_kills_fire_in_time_order_once_and_not_while_ending() {
        let mut p = policy(3);
        p.kills = vec![
            InjectedKill {
                agent: 2,
                at_ns: 3 * S,
            },
            InjectedKill {
                agent: 1,
                at_ns: 2 * S,
            },
        ];
        let mut book = Book::new(3);
        let all = |t| vec![running(T0, t); 3];
        assert!(p.decide(&mut book, &look(1.9, all(1.89))).is_empty());
        assert_eq!(
            p.decide(&mut book, &look(3.1, all(3.09))),
            vec![
                Action::Inject(InjectedKill {
                    agent: 1,
                    at_ns: 2 * S
                }),
                Action::Inject(InjectedKill {
                    agent: 2,
                    at_ns: 3 * S
                }),
            ]
        );
        assert!(p.decide(&mut book, &look(3.2, all(3.19))).is_empty());

        let mut book = Book::new(3);
        let mut seen = look(3.5, all(3.49));
        seen.stop_requested = true;
        assert_eq!(p.decide(&mut book, &seen), vec![Action::TerminateAll]);
    }

    #[test]
    fn no_restart_is_planned_past_the_end_or_while_ending() {
        let p = policy(2);
        // Dies just before the end: the next grid point lies beyond the duration.
        let mut book = Book::new(2);
        p.decide(
            &mut book,
            &look(19.7, vec![running(T0, 19.69), ended(false)]),
        );
        let a = p.decide(
            &mut book,
            &look(
                19.95,
                vec![
                    running(T0, 19.94),
                    AgentSeen {
                        process: Process::Absent,
                        last_sample_ns: None,
                    },
                ],
            ),
        );
        assert!(
            !a.iter().any(|a| matches!(a, Action::Restart { .. })),
            "{a:?}"
        );
        assert_eq!(book.restarts[1], 0);
    }
}
