//! The plain reference step, compiled for tests only: [`Engine::update`] as the deep
//! engine first wrote it, so that tests can check that every optimisation of the real
//! step computes the same thing: same parameters and batch in, bit-identical
//! parameters, optimiser states and metrics out on dfdx's own `gemm`, and equal to
//! rounding on the fast kernels.
//!
//! What it checks independently, written here a second time in the plain form: the
//! layers through dfdx's own ops (product, broadcast bias, ReLU; no fused op), every
//! tensor read through `as_vec`, the critic and actor losses and their gradients copied
//! out, Adam's step as a scalar loop on copied vectors, Polyak on copied vectors, and
//! fresh TADD snapshots.
//!
//! What it shares with the engine, by calling the engine's own functions: the target
//! actions with their smoothing noise (`Engine::next_actions`), which target networks
//! the rule reads and in which order (`Engine::target_networks`; their values it
//! computes network by network, not as the engine's ensemble), the target rule
//! ([`crate::targets`]) and the soft TD target ([`super::soft_td_targets`]). Those have tests of their own; here they are
//! not checked a second time.

use super::*;

/// Adam's step as first written (copies of the parameters, the scalar loop).
fn adam_step_slices_reference(opt: &mut Adam, params: &mut [&mut [f32]], grads: &[&[f32]]) {
    assert_eq!(params.len(), opt.m.len());
    assert_eq!(grads.len(), opt.m.len());
    let step = opt.begin_step();
    for ((p, g), (m, v)) in params
        .iter_mut()
        .zip(grads)
        .zip(opt.m.iter_mut().zip(opt.v.iter_mut()))
    {
        assert_eq!(p.len(), g.len());
        for i in 0..p.len() {
            step.apply(&mut p[i], g[i], &mut m[i], &mut v[i]);
        }
    }
}

fn adam_step_reference(opt: &mut Adam, params: &mut [&mut Mat], grads: &[Vec<f32>]) {
    let mut data: Vec<Vec<f32>> = params.iter().map(|p| p.as_vec()).collect();
    {
        let mut views: Vec<&mut [f32]> = data.iter_mut().map(|d| d.as_mut_slice()).collect();
        let gviews: Vec<&[f32]> = grads.iter().map(|g| g.as_slice()).collect();
        adam_step_slices_reference(opt, &mut views, &gviews);
    }
    for (p, d) in params.iter_mut().zip(&data) {
        p.copy_from(d);
    }
}

/// Polyak averaging as first written.
fn polyak_reference(target: &mut [&mut Mat], online: &[Mat], tau: f32) {
    assert_eq!(target.len(), online.len());
    for (t, o) in target.iter_mut().zip(online) {
        let mut tv = t.as_vec();
        let ov = o.as_vec();
        for (t, o) in tv.iter_mut().zip(&ov) {
            *t = tau * o + (1.0 - tau) * *t;
        }
        t.copy_from(&tv);
    }
}

impl Engine {
    /// [`Engine::target_values`] as first written: each target network's own forward
    /// pass, the columns interleaved into rows.
    fn target_values_reference(&self, sa_next: &Mat, n: usize) -> Vec<f32> {
        let nets = self.target_networks();
        let width = nets.len();
        let mut rows = vec![0.0; n * width];
        for (j, net) in nets.iter().enumerate() {
            for (i, v) in net.forward(sa_next.clone()).as_vec().iter().enumerate() {
                rows[i * width + j] = *v;
            }
        }
        rows
    }

    /// The reference of [`Engine::update`] (the same iteration of Algorithm 1's inner
    /// loop).
    pub fn update_reference(&mut self, batch: &Batch) -> Result<Metrics, EngineError> {
        crate::agents::kernels::linear::with_kernels(
            crate::agents::kernels::linear::Kernels::Dfdx,
            || self.update_reference_inner(batch),
        )
    }

    fn update_reference_inner(&mut self, batch: &Batch) -> Result<Metrics, EngineError> {
        let n = batch.len;
        let (od, ad) = (self.obs_dim, self.act_dim);
        if batch.obs.len() != n * od || batch.act.len() != n * ad || batch.reward.len() != n {
            return Err(EngineError::Shape(format!(
                "batch of {n}: {} obs, {} act, {} rewards",
                batch.obs.len(),
                batch.act.len(),
                batch.reward.len()
            )));
        }
        self.updates += 1;
        let update = self.updates;
        let diverged = |what| EngineError::Diverged { what, update };

        // 1. The target, tape-free.
        let next_obs = mat(&self.dev, batch.next_obs.clone(), n, od);
        let (a_next, log_pi_next) = self.next_actions(&next_obs, n)?;
        let sa_next = mat(
            &self.dev,
            concat_rows(&batch.next_obs, od, &a_next, ad),
            n,
            od + ad,
        );
        let q_next = self.target_values_reference(&sa_next, n);
        let reward: Vec<f32> = batch
            .reward
            .iter()
            .map(|r| r * self.spec.reward_scale as f32)
            .collect();
        let y = soft_td_targets(
            &reward,
            &batch.terminated,
            self.spec.gamma as f32,
            &q_next,
            &self.rule,
            self.alpha(),
            log_pi_next.as_deref(),
        )?;
        if !y.iter().all(|v| v.is_finite()) {
            return Err(diverged("target"));
        }

        // 2. Every critic: one step on mean (Q_i(s, a) - y)^2.
        let sa = mat(
            &self.dev,
            concat_rows(&batch.obs, od, &batch.act, ad),
            n,
            od + ad,
        );
        let y_t = mat(&self.dev, y, n, 1);
        let mut critic_loss = 0.0;
        let mut mean_q = 0.0;
        for i in 0..self.critics.len() {
            let q = self.critics[i].forward_traced(sa.retaped());
            if i == 0 {
                let qv = q.as_vec();
                mean_q = qv.iter().sum::<f32>() / n as f32;
            }
            let loss = (q - y_t.clone()).square().mean();
            let lv: f32 = loss.array();
            if !lv.is_finite() {
                return Err(diverged("critic loss"));
            }
            critic_loss += lv / self.critics.len() as f32;
            let grads = loss.backward();
            let g: Vec<Vec<f32>> = self.critics[i]
                .params()
                .iter()
                .map(|p| grads.get(p).as_vec())
                .collect();
            adam_step_reference(
                &mut self.critic_opts[i],
                &mut self.critics[i].params_mut(),
                &g,
            );
        }
        if !mean_q.is_finite() {
            return Err(diverged("Q-value"));
        }
        let mut metrics = Metrics {
            critic_loss,
            actor_loss: None,
            alpha: self.alpha(),
            mean_q,
            entropy: None,
        };

        // 3. Every D-th update: actor, alpha, targets.
        if update.is_multiple_of(self.spec.policy_delay as u64) {
            let obs = mat(&self.dev, batch.obs.clone(), n, od);
            let alpha = self.alpha();
            let (actions, log_pi) = if self.gaussian() {
                let kappa = mat(&self.dev, randn(&mut self.rng, n * ad), n, ad);
                let (a, lp) = self
                    .actor
                    .sample::<Train>(obs.clone(), &kappa, &self.bounds);
                (a, Some(lp))
            } else {
                (
                    self.actor.deterministic::<Train>(obs.clone(), &self.bounds),
                    None,
                )
            };
            let sa_pi = (obs.retaped::<OwnedTape<f32, Cpu>>(), actions).concat_along(Axis::<1>);
            let q_pi = match self.spec.actor_q {
                ActorQ::First => self.critics[0].forward(sa_pi),
                ActorQ::Min => {
                    // Copies without the actor's tape first; the last forward takes
                    // sa_pi itself, whose tape holds the actor's graph.
                    let others: Vec<_> = self.critics[1..]
                        .iter()
                        .map(|c| c.forward(sa_pi.retaped::<OwnedTape<f32, Cpu>>()))
                        .collect();
                    let mut q = self.critics[0].forward(sa_pi);
                    for qc in others {
                        q = q.minimum(qc);
                    }
                    q
                }
            };
            let q_pi = q_pi.reshape_like(&(n,));
            let mut log_pi_values = None;
            let loss = match log_pi {
                Some(lp) if self.soft() => {
                    log_pi_values = Some(lp.as_vec());
                    (lp * alpha - q_pi).mean()
                }
                _ => q_pi.negate().mean(),
            };
            let lv: f32 = loss.array();
            if !lv.is_finite() {
                return Err(diverged("actor loss"));
            }
            let grads = loss.backward();
            let g: Vec<Vec<f32>> = self
                .actor
                .params()
                .iter()
                .map(|p| grads.get(p).as_vec())
                .collect();
            adam_step_reference(&mut self.actor_opt, &mut self.actor.params_mut(), &g);
            metrics.actor_loss = Some(lv);

            if let Some(lp) = log_pi_values {
                let mean_lp = lp.iter().sum::<f32>() / n as f32;
                metrics.entropy = Some(-mean_lp);
                if self.spec.auto_alpha {
                    // J(alpha) = E[-alpha (log pi + H_0)], optimised in log alpha:
                    // dJ/d log alpha = -alpha (mean log pi + H_0).
                    let g = -self.alpha() * (mean_lp + self.target_entropy);
                    let mut la = [self.log_alpha];
                    adam_step_slices_reference(&mut self.alpha_opt, &mut [&mut la], &[&[g]]);
                    self.log_alpha = la[0];
                }
            }
            self.polyak_targets_reference(self.spec.tau as f32);
            metrics.alpha = self.alpha();
        }
        Ok(metrics)
    }

    /// `theta' <- tau theta + (1 - tau) theta'` for every target network, then (TADD)
    /// the newest target of each critic past the second joins its history.
    fn polyak_targets_reference(&mut self, tau: f32) {
        for (t, o) in self.critic_targets.iter_mut().zip(&self.critics) {
            polyak_reference(&mut t.params_mut(), &o.params(), tau);
        }
        if let Some(t) = &mut self.actor_target {
            polyak_reference(&mut t.params_mut(), &self.actor.params(), tau);
        }
        for (hist, t) in self
            .history
            .iter_mut()
            .zip(self.critic_targets.iter().skip(2))
        {
            hist.pop_front();
            hist.push_back(t.fresh_copy());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::kernels::linear::{with_kernels, Kernels};
    use crate::agents::measure::bench::random_replay;
    use crate::agents::replay::ReplayBuffer;
    use crate::config::spec::Algo;

    /// Updates compared per preset: covers the delayed actor (D = 2) and TADD's
    /// snapshot rotation (K = 5) more than once.
    const UPDATES: usize = 7;
    const SEED: u64 = 11;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn assert_same_state(a: &Engine, b: &Engine, what: &str) {
        let (pa, pb) = (a.named_params(), b.named_params());
        assert_eq!(pa.len(), pb.len());
        for ((na, ta), (nb, tb)) in pa.iter().zip(&pb) {
            assert_eq!(na, nb);
            assert!(
                bits(&ta.as_vec()) == bits(&tb.as_vec()),
                "{what}: {na} differs"
            );
        }
        for ((na, oa), (_, ob)) in a.named_optimisers().iter().zip(b.named_optimisers()) {
            assert_eq!(oa.t, ob.t, "{what}: {na}.t");
            for (x, y) in oa.m.iter().zip(&ob.m).chain(oa.v.iter().zip(&ob.v)) {
                assert!(bits(x) == bits(y), "{what}: {na} moments differ");
            }
        }
        assert_eq!(
            a.log_alpha.to_bits(),
            b.log_alpha.to_bits(),
            "{what}: alpha"
        );
        assert_eq!(a.rng, b.rng, "{what}: generator");
        assert_eq!(a.updates, b.updates);
    }

    fn metric_bits(m: &Metrics) -> [Option<u32>; 5] {
        [
            Some(m.critic_loss.to_bits()),
            m.actor_loss.map(f32::to_bits),
            Some(m.alpha.to_bits()),
            Some(m.mean_q.to_bits()),
            m.entropy.map(f32::to_bits),
        ]
    }

    /// The action box of both tests: bounds of three different widths and centres.
    const LOW: [f64; 3] = [-1.0, -0.4, 0.0];
    const HIGH: [f64; 3] = [1.0, 0.4, 2.0];

    /// The batches' generator and the replay buffer they are drawn from.
    fn replay() -> (ChaCha8Rng, ReplayBuffer) {
        let mut rng = ChaCha8Rng::seed_from_u64(SEED);
        let replay = random_replay(500, 11, &LOW, &HIGH, &mut rng);
        (rng, replay)
    }

    /// The same engine twice: one to run optimised, one for the reference.
    fn engines(spec: &Spec) -> (Engine, Engine) {
        let fast = Engine::new(spec.clone(), 11, &LOW, &HIGH, SEED).unwrap();
        let plain = Engine::new(spec.clone(), 11, &LOW, &HIGH, SEED).unwrap();
        (fast, plain)
    }

    /// Every preset, small: 64 x 48 units, batches of 32.
    fn presets() -> Vec<(String, Spec, usize)> {
        Algo::ALL
            .into_iter()
            .map(|algo| {
                let mut spec = Spec::preset(algo);
                spec.hidden = vec![64, 48];
                spec.batch_size = 32;
                (algo.to_string(), spec, UPDATES)
            })
            .collect()
    }

    /// Updates compared per ablation: two actor steps (D = 2) and, under TADD, the
    /// snapshot rotation.
    const ABLATION_UPDATES: usize = 4;

    /// The ablations: every preset's actor, temperature and delay with every target
    /// rule on every ensemble size the rule allows up to the most a spec takes (10
    /// critics), on 16 x 12 units and batches of 8, so that the 148 engines stay cheap.
    fn ablations() -> Vec<(String, Spec, usize)> {
        let mut out = Vec::new();
        for algo in Algo::ALL {
            for rule in crate::targets::RuleKind::ALL {
                for critics in rule.min_values()..=10 {
                    let mut spec = Spec::preset(algo);
                    spec.target_rule = rule;
                    spec.critics = critics;
                    spec.hidden = vec![16, 12];
                    spec.batch_size = 8;
                    let name = format!("{algo} with {critics} critics under {}", rule.name());
                    out.push((name, spec, ABLATION_UPDATES));
                }
            }
        }
        out
    }

    /// Tolerance: none. On dfdx's own `gemm` 0.15 the optimised step reorders no
    /// floating-point operation (the ensemble's products sum each critic's columns as
    /// its own layer does), so parameters, moments, temperature, generator state and
    /// metrics must be bit-identical to the reference's.
    fn bit_identical_on_gemm_0_15(cases: Vec<(String, Spec, usize)>) {
        let (mut rng, replay) = replay();
        for (name, spec, updates) in cases {
            let (mut fast, mut plain) = engines(&spec);
            assert_same_state(&fast, &plain, "at start");
            for k in 0..updates {
                let batch = replay.sample(spec.batch_size, &mut rng);
                let mf = with_kernels(Kernels::Gemm015, || fast.update(&batch)).unwrap();
                let mp = plain.update_reference(&batch).unwrap();
                assert_eq!(metric_bits(&mf), metric_bits(&mp), "{name} update {k}");
                assert_same_state(&fast, &plain, &format!("{name} update {k}"));
            }
        }
    }

    #[test]
    fn optimised_update_on_gemm_0_15_is_bit_identical_to_the_reference() {
        bit_identical_on_gemm_0_15(presets());
    }

    #[test]
    fn every_ablation_on_gemm_0_15_is_bit_identical_to_the_reference() {
        let cases = ablations();
        assert_eq!(cases.len(), 4 * (10 + 9 + 10 + 8));
        bit_identical_on_gemm_0_15(cases);
    }

    /// `|a - b| / max(|b|, 1e-3)`.
    fn rel(a: f32, b: f32) -> f64 {
        (a as f64 - b as f64).abs() / (b as f64).abs().max(1e-3)
    }

    /// The fast kernels (`gemm` 0.19) sum each product in another order, so the step
    /// differs from the reference by f32 rounding, carried through Adam. Tolerances:
    /// every metric within 1e-4 relative at every update, and every parameter tensor's
    /// total change over the updates within 1e-3 of the reference's change (relative
    /// Frobenius distance). Measured: at most 4.4e-5 (a TADD target tensor, whose change
    /// is one small Polyak step), 2e-6 elsewhere; a wrong gradient gives order 1.
    const METRIC_REL_TOL: f64 = 1e-4;
    const CHANGE_REL_TOL: f64 = 1e-3;

    fn matches_to_rounding_on_the_fast_kernels(cases: Vec<(String, Spec, usize)>) {
        let (mut rng, replay) = replay();
        for (algo, spec, updates) in cases {
            let (mut fast, mut plain) = engines(&spec);
            let start: Vec<Vec<f32>> = plain
                .named_params()
                .iter()
                .map(|(_, p)| p.as_vec())
                .collect();
            for k in 0..updates {
                let batch = replay.sample(spec.batch_size, &mut rng);
                let mf = with_kernels(Kernels::Fast, || fast.update(&batch)).unwrap();
                let mp = plain.update_reference(&batch).unwrap();
                let pairs = [
                    (Some(mf.critic_loss), Some(mp.critic_loss)),
                    (mf.actor_loss, mp.actor_loss),
                    (Some(mf.alpha), Some(mp.alpha)),
                    (Some(mf.mean_q), Some(mp.mean_q)),
                    (mf.entropy, mp.entropy),
                ];
                for (i, pair) in pairs.into_iter().enumerate() {
                    match pair {
                        (Some(a), Some(b)) => assert!(
                            rel(a, b) < METRIC_REL_TOL,
                            "{algo} update {k}: metric {i}: {a} vs {b}"
                        ),
                        (None, None) => {}
                        _ => panic!("{algo} update {k}: metric {i} present in one step only"),
                    }
                }
            }
            assert_eq!(fast.rng, plain.rng, "{algo}: generator");
            for (((name, pf), (_, pp)), p0) in fast
                .named_params()
                .iter()
                .zip(plain.named_params())
                .zip(&start)
            {
                let (pf, pp) = (pf.as_vec(), pp.as_vec());
                let (mut num, mut den) = (0.0f64, 0.0f64);
                for ((f, p), s) in pf.iter().zip(&pp).zip(p0) {
                    num += (*f as f64 - *p as f64).powi(2);
                    den += (*p as f64 - *s as f64).powi(2);
                }
                // Tensors no update touched (targets of TD3 before its Polyak) are equal.
                let dist = if den == 0.0 {
                    num.sqrt()
                } else {
                    (num / den).sqrt()
                };
                assert!(
                    dist < CHANGE_REL_TOL,
                    "{algo}: {name}: change differs by {dist:.2e}"
                );
            }
        }
    }

    #[test]
    fn optimised_update_on_the_fast_kernels_matches_the_reference_to_rounding() {
        matches_to_rounding_on_the_fast_kernels(presets());
    }

    #[test]
    fn every_ablation_on_the_fast_kernels_matches_the_reference_to_rounding() {
        matches_to_rounding_on_the_fast_kernels(ablations());
    }
}
