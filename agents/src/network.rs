//! Software network model per edge: injected delay and loss, bounded by M T.
//!
//! The kernel of the test box has no netem, so delay and loss are injected in software,
//! on the receiving side, with the same code in the simulator and in the real transport.
//! Every packet gets its delay and its loss decision from a counter-based generator keyed
//! by (seed, sender, receiver, sample index): the same seed gives the same network in the
//! simulator and in a real run, whatever the order in which packets happen to arrive.
//!
//! Assumption (1) of seed 001 says the newest packet a receiver holds from a neighbour is at
//! most `M T` old, whatever the delay and loss. [`DelayLine::release`] enforces it: when the
//! newest visible packet would be older than the bound, the oldest packet in flight that is
//! still young enough is released at once (counted as `forced`), even if it was delayed
//! longer or drawn as lost.
//!
//! The visibility rule, the same in virtual time and on processes: packet k of agent j,
//! stamped at its sample instant `s_j(k) = kT + eps_j` with injected delay `d`, is visible
//! to a receiver from the logical instant `s_j(k) + P_j + d`, where `P_j` is the sender's
//! publish allowance ([`publish_allowance_ns`]); a receiver uses it at its first sample at
//! or after that instant, and holds a packet that arrived earlier back until then. No
//! clock reading enters the rule, so a process keeps it whenever the packet reached it by
//! then; one that arrived later (a host stall: the sender published after its allowance)
//! is counted by the receiving inbox as late.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The lateness margin of a period T: T / 40 (500 us at 20 ms). A sender's packet is
/// given it after its declared budget ([`publish_allowance_ns`]), and a `pipeline` child
/// samples that long after its parents' budgets, for their release lateness.
pub fn lateness_margin_ns(period_ns: i64) -> i64 {
    period_ns / 40
}

/// The publish allowance `P_j` of a sender: its declared compute budget
/// (`executor.budgets_us`, 0 when the file declares none) plus the lateness margin
/// ([`lateness_margin_ns`]). A budget the executor measures is left out: it differs from
/// host to host and run to run, and the rule must not.
pub fn publish_allowance_ns(declared_budget_ns: Option<i64>, period_ns: i64) -> i64 {
    declared_budget_ns.unwrap_or(0) + lateness_margin_ns(period_ns)
}

/// [`publish_allowance_ns`] of each of `n` agents, from the declared budgets if any.
pub fn publish_allowances_ns(declared: Option<&[i64]>, n: usize, period_ns: i64) -> Vec<i64> {
    (0..n)
        .map(|i| publish_allowance_ns(declared.map(|b| b[i]), period_ns))
        .collect()
}

/// Delay of one packet, added to its sender's publish allowance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DelayDistribution {
    /// Every packet takes `ms`.
    Fixed { ms: f64 },
    /// Uniform in `[min_ms, max_ms]`.
    Uniform { min_ms: f64, max_ms: f64 },
    /// Normal with `mean_ms` and `std_ms`, truncated to `[min_ms, max_ms]` by redrawing.
    Normal {
        mean_ms: f64,
        std_ms: f64,
        min_ms: f64,
        max_ms: f64,
    },
}

impl DelayDistribution {
    /// No added delay.
    pub const NONE: DelayDistribution = DelayDistribution::Fixed { ms: 0.0 };

    /// The largest delay this distribution can draw, ms.
    pub fn max_ms(&self) -> f64 {
        match *self {
            DelayDistribution::Fixed { ms } => ms,
            DelayDistribution::Uniform { max_ms, .. } => max_ms,
            DelayDistribution::Normal { max_ms, .. } => max_ms,
        }
    }

    /// Checks the parameters; the message names the field and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        let finite_nonneg = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("`{name}` = {v}: must be a finite number >= 0 (ms)"))
            }
        };
        match *self {
            DelayDistribution::Fixed { ms } => finite_nonneg("ms", ms),
            DelayDistribution::Uniform { min_ms, max_ms } => {
                finite_nonneg("min_ms", min_ms)?;
                finite_nonneg("max_ms", max_ms)?;
                if min_ms > max_ms {
                    return Err(format!(
                        "`min_ms` = {min_ms} is above `max_ms` = {max_ms}: need min_ms <= max_ms"
                    ));
                }
                Ok(())
            }
            DelayDistribution::Normal {
                mean_ms,
                std_ms,
                min_ms,
                max_ms,
            } => {
                finite_nonneg("mean_ms", mean_ms)?;
                finite_nonneg("std_ms", std_ms)?;
                finite_nonneg("min_ms", min_ms)?;
                finite_nonneg("max_ms", max_ms)?;
                if min_ms > max_ms {
                    return Err(format!(
                        "`min_ms` = {min_ms} is above `max_ms` = {max_ms}: need min_ms <= max_ms"
                    ));
                }
                if mean_ms < min_ms || mean_ms > max_ms {
                    return Err(format!(
                        "`mean_ms` = {mean_ms} lies outside [min_ms, max_ms] = [{min_ms}, {max_ms}]"
                    ));
                }
                Ok(())
            }
        }
    }

    fn draw_ns(&self, rng: &mut ChaCha8Rng) -> i64 {
        let ms = match *self {
            DelayDistribution::Fixed { ms } => ms,
            DelayDistribution::Uniform { min_ms, max_ms } => {
                if max_ms > min_ms {
                    rng.random_range(min_ms..=max_ms)
                } else {
                    min_ms
                }
            }
            DelayDistribution::Normal {
                mean_ms,
                std_ms,
                min_ms,
                max_ms,
            } => match Normal::new(mean_ms, std_ms) {
                Ok(normal) if std_ms > 0.0 => {
                    // Redraw until inside the bounds; the mean lies inside, so a draw lands
                    // there with probability >= the mass within one side: cap the redraws.
                    let mut v = mean_ms;
                    for _ in 0..64 {
                        let d = normal.sample(rng);
                        if (min_ms..=max_ms).contains(&d) {
                            v = d;
                            break;
                        }
                    }
                    v
                }
                _ => mean_ms,
            },
        };
        (ms * 1e6).round() as i64
    }
}

/// Delay and loss of one edge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkModel {
    pub delay: DelayDistribution,
    /// Probability that a packet is lost, in [0, 1).
    pub loss: f64,
}

impl LinkModel {
    /// A perfect link: no delay, no loss.
    pub const IDEAL: LinkModel = LinkModel {
        delay: DelayDistribution::NONE,
        loss: 0.0,
    };
}

/// What the network does to one packet: its injected delay and whether it is lost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PacketFateDraw {
    pub delay_ns: i64,
    pub lost: bool,
}

/// Draws the fate of packet `sample_index` on edge `from -> to`: a pure function of its
/// arguments, so reordering or losing other packets never changes it.
pub fn draw_fate(
    model: &LinkModel,
    seed: u64,
    from: u32,
    to: u32,
    sample_index: u64,
) -> PacketFateDraw {
    // A fixed delay without loss needs no randomness: seeding a generator per packet is
    // most of a receiver's network-model cost, and every ideal link is such a link.
    if let DelayDistribution::Fixed { ms } = model.delay
        && model.loss == 0.0
    {
        return PacketFateDraw {
            delay_ns: (ms * 1e6).round() as i64,
            lost: false,
        };
    }
    let key = splitmix(
        splitmix(splitmix(seed ^ 0x5068_616c_616e_7821) ^ u64::from(from)) ^ (u64::from(to) << 32),
    ) ^ sample_index;
    let mut rng = ChaCha8Rng::seed_from_u64(splitmix(key));
    let delay_ns = model.delay.draw_ns(&mut rng);
    let lost = model.loss > 0.0 && rng.random::<f64>() < model.loss;
    PacketFateDraw { delay_ns, lost }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// How a packet left the delay line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Release {
    /// Its injected delay had passed.
    OnTime,
    /// Released early (or despite its loss draw) to keep the bound M T.
    Forced,
}

/// Counters of one delay line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LineCounters {
    /// Packets that became visible.
    pub delivered: u64,
    /// Of those, released by the bound rule.
    pub forced: u64,
    /// Lost by injection and never needed for the bound.
    pub dropped: u64,
    /// Superseded: a newer packet became visible first (reordering), or too old to matter.
    pub stale: u64,
    /// Pushed while every slot was in use; the oldest in-flight packet made room.
    pub overflow: u64,
}

/// A packet the line took in: where its payload goes, and when it is due.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Admitted {
    /// The payload slot.
    pub slot: usize,
    /// The logical instant it is visible from: stamp + publish allowance + delay.
    pub visible_ns: i64,
    /// Drawn as lost (it may still be forced out to keep the bound).
    pub lost: bool,
}

#[derive(Clone, Copy, Debug)]
struct InFlight {
    slot: usize,
    sample_ns: i64,
    release_ns: i64,
    lost: bool,
}

/// The packets in flight on one edge, with their injected release times.
///
/// It keeps metadata only: the caller stores payloads in its own pool of `capacity()`
/// slots, indexed by the slot numbers this line hands out. Nothing allocates after `new`.
#[derive(Clone, Debug)]
pub struct DelayLine {
    model: LinkModel,
    seed: u64,
    from: u32,
    to: u32,
    bound_ns: i64,
    /// The sender's publish allowance P_j, ns.
    publish_ns: i64,
    in_flight: Vec<InFlight>,
    free: Vec<usize>,
    newest_visible_ns: Option<i64>,
    oldest_seen_ns: Option<i64>,
    counters: LineCounters,
}

impl DelayLine {
    /// A line for edge `from -> to` with bound `bound_ns` (= M T) holding at most
    /// `capacity` packets in flight (M + 4 is enough when the delay never exceeds M T),
    /// whose sender has the publish allowance `publish_ns` ([`publish_allowance_ns`]).
    pub fn new(
        model: LinkModel,
        seed: u64,
        (from, to): (u32, u32),
        bound_ns: i64,
        publish_ns: i64,
        capacity: usize,
    ) -> Self {
        let capacity = capacity.max(2);
        DelayLine {
            model,
            seed,
            from,
            to,
            bound_ns,
            publish_ns,
            in_flight: Vec::with_capacity(capacity),
            free: (0..capacity).rev().collect(),
            newest_visible_ns: None,
            oldest_seen_ns: None,
            counters: LineCounters::default(),
        }
    }

    /// Number of payload slots the caller must provide.
    pub fn capacity(&self) -> usize {
        self.in_flight.capacity()
    }

    pub fn counters(&self) -> LineCounters {
        self.counters
    }

    /// Stamp of the newest packet made visible so far.
    pub fn newest_visible_ns(&self) -> Option<i64> {
        self.newest_visible_ns
    }

    /// Admits packet `sample_index`, stamped `sample_ns`, whenever it reached the receiver:
    /// it is due at `sample_ns` + the publish allowance + its drawn delay, however early
    /// or late it came. Returns where its payload goes and when it is due, or None when it
    /// is already older than a visible packet (counted stale).
    pub fn push(&mut self, sample_index: u64, sample_ns: i64) -> Option<Admitted> {
        if self.newest_visible_ns.is_some_and(|v| sample_ns <= v) {
            self.counters.stale += 1;
            return None;
        }
        self.oldest_seen_ns = Some(self.oldest_seen_ns.map_or(sample_ns, |o| o.min(sample_ns)));
        let fate = draw_fate(&self.model, self.seed, self.from, self.to, sample_index);
        if self.free.is_empty() {
            let oldest = (0..self.in_flight.len())
                .min_by_key(|&i| self.in_flight[i].sample_ns)
                .expect("a line with no free slot has packets in flight");
            let gone = self.in_flight.swap_remove(oldest);
            self.free.push(gone.slot);
            self.counters.overflow += 1;
        }
        let slot = self.free.pop().expect("a slot was just freed");
        let visible_ns = sample_ns
            .saturating_add(self.publish_ns)
            .saturating_add(fate.delay_ns);
        self.in_flight.push(InFlight {
            slot,
            sample_ns,
            release_ns: visible_ns,
            lost: fate.lost,
        });
        Some(Admitted {
            slot,
            visible_ns,
            lost: fate.lost,
        })
    }

    /// At receiver time `now_ns` (its sample instant), finds the packet that becomes the
    /// newest visible one, if any, and calls `deliver(slot, how)` for it. Packets it
    /// supersedes, and lost packets too old to be forced, are retired; their slots are free
    /// again after this call returns.
    pub fn release(&mut self, now_ns: i64, mut deliver: impl FnMut(usize, Release)) {
        let newest_on_time = self
            .in_flight
            .iter()
            .filter(|p| !p.lost && p.release_ns <= now_ns)
            .max_by_key(|p| p.sample_ns)
            .copied();
        let mut chosen = newest_on_time.map(|p| (p, Release::OnTime));
        let limit = now_ns - self.bound_ns;
        let visible_after = chosen.map(|(p, _)| p.sample_ns).or(self.newest_visible_ns);
        let sent_long_enough_ago = self.oldest_seen_ns.is_some_and(|o| o <= limit);
        if sent_long_enough_ago && visible_after.is_none_or(|v| v < limit) {
            // The bound would break: release the oldest packet still young enough.
            if let Some(p) = self
                .in_flight
                .iter()
                .filter(|p| p.sample_ns >= limit && p.sample_ns <= now_ns)
                .min_by_key(|p| p.sample_ns)
                .copied()
            {
                chosen = Some((p, Release::Forced));
            }
        }
        if let Some((p, how)) = chosen {
            deliver(p.slot, how);
            self.counters.delivered += 1;
            if how == Release::Forced {
                self.counters.forced += 1;
            }
            self.newest_visible_ns = Some(p.sample_ns);
        }
        let newest = self.newest_visible_ns;
        let (counters, free) = (&mut self.counters, &mut self.free);
        self.in_flight.retain(|q| {
            let superseded = newest.is_some_and(|v| q.sample_ns <= v);
            let expired_loss = q.lost && q.sample_ns < limit;
            if superseded || expired_loss {
                if Some(q.sample_ns) != newest {
                    if q.lost {
                        counters.dropped += 1;
                    } else {
                        counters.stale += 1;
                    }
                }
                free.push(q.slot);
                false
            } else {
                true
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: i64 = 20_000_000;

    fn lossy(max_ms: f64, loss: f64) -> LinkModel {
        LinkModel {
            delay: DelayDistribution::Uniform {
                min_ms: 0.0,
                max_ms,
            },
            loss,
        }
    }

    /// Runs a line with sender and receiver on the same grid (receiver lagging by
    /// `phase_ns`) and returns the age of the newest visible packet at each receiver sample.
    fn ages(
        model: LinkModel,
        m: i64,
        phase_ns: i64,
        samples: u64,
        seed: u64,
    ) -> (Vec<i64>, LineCounters) {
        let mut line = DelayLine::new(model, seed, (0, 1), m * T, 0, m as usize + 4);
        let mut visible: Option<i64> = None;
        let mut slot_stamp = vec![0i64; line.capacity()];
        let mut out = Vec::new();
        for k in 0..samples {
            let stamp = k as i64 * T;
            if let Some(a) = line.push(k, stamp) {
                slot_stamp[a.slot] = stamp;
            }
            let now = stamp + phase_ns;
            line.release(now, |slot, _| visible = Some(slot_stamp[slot]));
            if let Some(v) = visible {
                out.push(now - v);
            }
        }
        (out, line.counters())
    }

    #[test]
    fn newest_packet_is_never_older_than_m_t_under_delay_and_loss() {
        for seed in 0..20 {
            let (ages, c) = ages(lossy(100.0, 0.3), 5, 7_000_000, 2000, seed);
            assert!(
                ages.iter().all(|&a| a <= 5 * T),
                "seed {seed}: age above M T"
            );
            assert!(c.forced > 0, "seed {seed}: the bound was never needed");
            assert!(c.dropped > 0);
        }
    }

    #[test]
    fn a_fixed_lossless_link_gives_its_delay_to_every_packet_whatever_the_seed() {
        let m = LinkModel {
            delay: DelayDistribution::Fixed { ms: 2.5 },
            loss: 0.0,
        };
        for (seed, k) in [(0, 0), (7, 3), (u64::MAX, 1 << 40)] {
            let f = draw_fate(&m, seed, 1, 2, k);
            assert_eq!((f.delay_ns, f.lost), (2_500_000, false));
            assert_eq!(draw_fate(&LinkModel::IDEAL, seed, 1, 2, k).delay_ns, 0);
        }
    }

    #[test]
    fn same_seed_gives_the_same_fates_and_another_seed_differs() {
        let m = lossy(80.0, 0.1);
        let a: Vec<_> = (0..100).map(|k| draw_fate(&m, 7, 0, 1, k)).collect();
        let b: Vec<_> = (0..100).map(|k| draw_fate(&m, 7, 0, 1, k)).collect();
        let c: Vec<_> = (0..100).map(|k| draw_fate(&m, 8, 0, 1, k)).collect();
        let d: Vec<_> = (0..100).map(|k| draw_fate(&m, 7, 0, 2, k)).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn uniform_delay_stays_within_its_bounds() {
        let m = LinkModel {
            delay: DelayDistribution::Uniform {
                min_ms: 10.0,
                max_ms: 30.0,
            },
            loss: 0.0,
        };
        for k in 0..1000 {
            let f = draw_fate(&m, 1, 0, 1, k);
            assert!((10_000_000..=30_000_000).contains(&f.delay_ns));
            assert!(!f.lost);
        }
    }

    #[test]
    fn truncated_normal_stays_within_its_bounds() {
        let m = LinkModel {
            delay: DelayDistribution::Normal {
                mean_ms: 50.0,
                std_ms: 40.0,
                min_ms: 20.0,
                max_ms: 90.0,
            },
            loss: 0.0,
        };
        let mut sum = 0.0;
        for k in 0..2000 {
            let f = draw_fate(&m, 3, 1, 2, k);
            assert!((20_000_000..=90_000_000).contains(&f.delay_ns));
            sum += f.delay_ns as f64;
        }
        let mean_ms = sum / 2000.0 / 1e6;
        assert!((40.0..60.0).contains(&mean_ms), "mean {mean_ms} ms");
    }

    #[test]
    fn ideal_link_delivers_every_packet_at_its_first_sample() {
        let (ages, c) = ages(LinkModel::IDEAL, 1, 3_000_000, 100, 0);
        assert!(ages.iter().all(|&a| a == 3_000_000));
        assert_eq!(c.delivered, 100);
        assert_eq!(c.forced + c.dropped + c.stale + c.overflow, 0);
    }

    #[test]
    fn fixed_delay_of_m_t_gives_age_m_t_on_a_common_grid() {
        let m = LinkModel {
            delay: DelayDistribution::Fixed { ms: 100.0 },
            loss: 0.0,
        };
        let (ages, _) = ages(m, 5, 0, 100, 0);
        assert!(ages.iter().all(|&a| a == 5 * T));
    }

    #[test]
    fn validation_names_the_field() {
        let bad = DelayDistribution::Uniform {
            min_ms: 5.0,
            max_ms: 1.0,
        };
        assert!(bad.validate().unwrap_err().contains("min_ms"));
        let bad = DelayDistribution::Fixed { ms: f64::NAN };
        assert!(bad.validate().unwrap_err().contains("`ms`"));
    }

    /// The rule: a packet is due at its stamp + its sender's publish allowance + its drawn
    /// delay, whenever it reached the receiver. A user's model seen (edge 3 -> 4, seed 7,
    /// sample 1 stamped 13.75 ms, drawn delay 11.12 ms) once met the receiver's sample at
    /// 25 ms in the simulation, which sent it at its stamp, but not on processes, which
    /// sent it 0.19 ms later after the compute: a packet the run never showed. Now the
    /// instant no longer depends on the send or the arrival, so both agree.
    #[test]
    fn a_packet_is_due_at_its_stamp_plus_allowance_and_delay_whenever_it_arrived() {
        let model = lossy(30.0, 0.1);
        let fate = draw_fate(&model, 7, 3, 4, 1);
        assert_eq!(
            (fate.delay_ns / 10_000, fate.lost),
            (1112, false),
            "{fate:?}"
        );
        // Receiver 4 drains at its samples 15, 25 and 35 ms; packet 1 reaches it before
        // the drain at `arrives_by_ns`, sent with publish allowance `publish_ns`.
        let seen_at_25 = |publish_ns: i64, arrives_by_ns: i64| {
            let mut line = DelayLine::new(model, 7, (3, 4), 50_000_000, publish_ns, 9);
            let mut seen = None;
            for recv_ns in [15_000_000i64, 25_000_000] {
                if recv_ns == arrives_by_ns {
                    let due = line.push(1, 13_750_000).unwrap();
                    assert_eq!(due.visible_ns, 13_750_000 + publish_ns + fate.delay_ns);
                }
                line.release(recv_ns, |_, how| seen = Some((recv_ns, how)));
            }
            seen
        };
        // Due at 24.97 ms: used at 25 ms, whether it came early or just before.
        for arrives_by in [15_000_000, 25_000_000] {
            assert_eq!(
                seen_at_25(100_000, arrives_by),
                Some((25_000_000, Release::OnTime))
            );
        }
        // Due at 25.12 ms (the margin T / 40 at T = 10 ms): at neither, even if there.
        assert_eq!(lateness_margin_ns(10_000_000), 250_000);
        for arrives_by in [15_000_000, 25_000_000] {
            assert_eq!(seen_at_25(250_000, arrives_by), None);
        }
    }

    #[test]
    fn the_allowance_is_the_declared_budget_plus_the_margin_and_never_a_measured_one() {
        assert_eq!(publish_allowance_ns(None, 20_000_000), 500_000);
        assert_eq!(publish_allowance_ns(Some(60_000), 20_000_000), 560_000);
        assert_eq!(
            publish_allowances_ns(Some(&[10_000, 20_000]), 2, 20_000_000),
            [510_000, 520_000]
        );
        assert_eq!(publish_allowances_ns(None, 2, 4_000), [100, 100]);
    }
}
