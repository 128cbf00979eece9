//! OPAC (Algorithm 1 of the paper) on one task, top to bottom, in the spirit of
//! CleanRL's single files. The engine's `update` is steps 7-13 of the algorithm box;
//! everything else is here.
//!
//!     cargo run --release --example train_opac -- [TASK] [STEPS] [SEED]
//!
//! defaults: InvertedPendulum-v5, 20000 steps, seed 0. It prints an evaluation every
//! 2,500 steps; `opac train` is the same loop with logs, checkpoints and a curve.

use opac::agents::replay::ReplayBuffer;
use opac::agents::run::collect::{evaluate, Behaviour, Collector};
use opac::agents::Engine;
use opac::config::spec::{Algo, Spec};
use opac::progress::Silent;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let task = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("InvertedPendulum-v5");
    let total_steps: usize = args
        .get(2)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20_000);
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(0);
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()?;

    // Table 4, OPAC column: 3 critics, mst target, 2 x 512, batch 256, D = 2, tau = 0.005,
    // gamma = 0.99, Adam 3e-4, policy noise N(0, 0.2) clipped to 0.5, exploration N(0, 0.1).
    let mut spec = Spec::preset(Algo::Opac);
    // The paper's 10,000 random steps are a third of this short budget; use 5,000.
    spec.random_steps = 5_000;

    let env = opac::envs::make(task)?;
    let mut eval_env = opac::envs::make(task)?;
    let (obs_dim, act_dim) = (env.spec().obs_dim, env.spec().act_dim);
    let (low, high) = (env.spec().act_low.clone(), env.spec().act_high.clone());

    // Initialise theta, phi_1..3 and the targets theta' <- theta, phi'_i <- phi_i.
    let mut agent = Engine::new(spec.clone(), obs_dim, &low, &high, seed)?;
    // Initialise the replay buffer R.
    let mut replay = ReplayBuffer::new(spec.buffer_size.min(total_steps), obs_dim, act_dim, None);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let mut sample_rng = ChaCha8Rng::seed_from_u64(seed + 2);

    // The environment, reset for the first episode.
    let mut collector = Collector::new(env, seed);
    for t in 1..=total_steps {
        // a ~ pi_theta(.|s) + eta, eta ~ N(0, 0.1), clipped (uniform for the first steps);
        // observe r and s'; store (s, a, r, s', terminated, truncated) in R; at the
        // episode's end, reset.
        let behaviour = if t <= spec.random_steps {
            Behaviour::Uniform
        } else {
            Behaviour::Policy(&agent)
        };
        collector.step(behaviour, &mut rng, &mut replay)?;

        // Algorithm 1 updates at every t, the random phase included, once R holds a batch.
        if t > spec.learning_starts && replay.len() >= spec.batch_size {
            // Sample a batch B from R.
            let batch = replay.sample(spec.batch_size, &mut sample_rng);
            // a' = a~ + clip(eta), a~ ~ pi_theta'(.|s');
            // y = r + gamma (1 - d) (mst_i Q_phi'_i(s', a') - alpha log pi_theta'(a~|s'));
            // each critic: one Adam step on mean (Q_phi_i(s, a) - y)^2;
            // if t mod D = 0: actor on mean(alpha log pi - Q_phi_1(s, a~)), alpha on J(alpha),
            // and theta' <- tau theta + (1 - tau) theta', phi'_i likewise.
            let m = agent.update(&batch)?;
            if t % 1_000 == 0 {
                println!(
                    "step {t}: critic loss {:.4}, mean Q {:.2}, alpha {:.4}",
                    m.critic_loss, m.mean_q, m.alpha
                );
            }
        }
        if t % 2_500 == 0 {
            // Deterministic policy (the mean action), no noise, undiscounted return.
            let e = evaluate(&agent, eval_env.as_mut(), 10, seed, &Silent)?;
            println!("step {t}: evaluation return {:.1} ± {:.1}", e.mean, e.std);
        }
    }
    Ok(())
}
