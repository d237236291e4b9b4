//! SAC benchmarks (issue #5): gradient updates per second of the G-SAC
//! learner with 256-256 MLPs at batch 256 (twin critics, targets, actor,
//! both temperatures: one `Agent::update`), the same at 128-128 (the width
//! the shipped models use), and the decision latency at batch 1 — the
//! plain-`f32` actor `guidec run` uses, and candle's forward pass for
//! comparison.
//!
//! `cargo bench --bench sac`. Set `RAYON_NUM_THREADS=1` to see candle
//! without its thread pool (faster for these small operations on 2 cores).
//! Environment steps per second during training are printed by
//! `guidec train` and compared with Stable-Baselines3 by `bench/sb3_sac.py`.

use candle_core::{Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use guidec::policy::ObsVariant;
use guidec::policy::replay::Replay;
use guidec::policy::sac::{Agent, SacConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn filled(obs_len: usize, rng: &mut ChaCha8Rng) -> Replay {
    let mut r = Replay::new(obs_len, 10_000);
    for _ in 0..10_000 {
        let o: Vec<f32> = (0..obs_len).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n: Vec<f32> = (0..obs_len).map(|_| rng.random_range(-1.0..1.0)).collect();
        r.push(
            &o,
            [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            rng.random::<bool>(),
            rng.random_range(-1.0..1.0),
            &n,
            rng.random::<f32>() < 0.01,
        );
    }
    r
}

fn bench(c: &mut Criterion) {
    let obs_len = ObsVariant::Guided.len();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let replay = filled(obs_len, &mut rng);
    let mut g = c.benchmark_group("sac");
    g.sample_size(20);
    for hidden in [256usize, 128] {
        let cfg = SacConfig {
            hidden: vec![hidden, hidden],
            ..SacConfig::default()
        };
        let mut agent = Agent::new(cfg, obs_len, &mut rng).expect("agent");
        g.bench_function(format!("update_{hidden}x{hidden}_batch256"), |b| {
            b.iter(|| {
                let batch = replay.sample(256, &mut rng).expect("batch");
                black_box(agent.update(&batch, &mut rng).expect("update"))
            })
        });
        let x: Vec<f32> = (0..obs_len).map(|i| (i as f32 * 0.1).sin()).collect();
        let fast = agent.actor.to_fast().expect("fast");
        g.bench_function(format!("decision_batch1_fast_{hidden}x{hidden}"), |b| {
            b.iter(|| black_box(fast.forward(black_box(&x))))
        });
        let t = Tensor::from_slice(&x, (1, obs_len), &Device::Cpu).expect("tensor");
        g.bench_function(format!("decision_batch1_candle_{hidden}x{hidden}"), |b| {
            b.iter(|| black_box(agent.actor.forward(black_box(&t)).expect("forward")))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
