//! SAC benchmarks (issue #5): gradient updates per second of the G-SAC
//! learner with 256-256 MLPs at batch 256 (twin critics, targets, actor,
//! both temperatures: one `Agent::update`), the same at 128-128 (the width
//! the shipped models use), and the decision latency at batch 1 — the
//! plain-`f32` actor `guidec run` uses, and candle's forward pass for
//! comparison.
//!
//! `cargo bench --bench sac`. Like `guidec train`, it runs candle's matrix
//! products on one thread unless `RAYON_NUM_THREADS` is set (the binary's
//! default, the fastest on 2 cores; the update's own second thread does
//! the rest), so the figures are the trainer's. Without the variable
//! candle would also read `/proc/cpuinfo` for its thread count on every
//! product (7 % of the bench's `perf` samples, session 39).
//! Environment steps per second during training are printed by
//! `guidec train` and compared with Stable-Baselines3 by `bench/sb3_sac.py`.
//!
//! It also prints the machine's own ceiling (about 2 s, not a criterion
//! measurement): independent fp32 fused multiply-adds on one thread and on
//! every core, 8 lanes wide and, where the CPU has AVX-512F (where the
//! update's large products use it, `policy::wide`), 16, and the least
//! time one update's matrix products could take at the widest rate, so
//! the SB3 ratio can be set against what the CPU allows (ARCHITECTURE.md,
//! `bench/sb3_sac.py`).

use candle_core::{Device, Tensor};
use criterion::{Criterion, criterion_group};
use guidec::policy::ObsVariant;
use guidec::policy::replay::Replay;
use guidec::policy::sac::{Agent, SacConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

// the binary's allocator (src/main.rs), so the figures are the binary's
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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

/// Multiply-adds per sample in the matrix products of one G-SAC update with
/// two hidden layers of `h`, counted at their least: nothing recomputed, no
/// gradient a step does not use. The actor is obs → h → h → 6, each critic
/// (obs + 2) → h → h → 2 (a Q per η). The critic step: the actor at s′,
/// both target critics and both critics forward, the critics' weight
/// gradients and their input gradients below the output (not into the
/// first layer's inputs). The actor step: the actor and both critics
/// forward, both critics' input gradients down to the action inputs only,
/// the actor's weight gradients and its input gradients below the output.
/// Biases, activations, the temperatures and Adam are left out (they are
/// O(h²), not O(batch · h²)).
fn update_macs_per_sample(obs: usize, h: usize) -> usize {
    let actor = obs * h + h * h + h * 6;
    let critic = (obs + 2) * h + h * h + h * 2;
    let critic_below_output = h * h + h * 2;
    let critic_step = actor + 4 * critic + 2 * critic + 2 * critic_below_output;
    let critic_to_action = h * h + h * 2 + 2 * h;
    let actor_step = actor + 2 * critic + 2 * critic_to_action + actor + (h * h + h * 6);
    critic_step + actor_step
}

/// Independent chains of 8-lane fp32 FMAs: 12 chains cover the latency of
/// two FMA pipes, so this runs at the core's peak. The lanes start apart
/// so nothing can be folded.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_chains(iters: u64, seed: f32) -> f32 {
    use std::arch::x86_64::*;
    let m = _mm256_set1_ps(0.999_999_9);
    let c = _mm256_set1_ps(1e-7);
    let mut x = [_mm256_setzero_ps(); 12];
    for (i, v) in x.iter_mut().enumerate() {
        let s = seed + i as f32;
        *v = _mm256_setr_ps(s, s + 0.1, s + 0.2, s + 0.3, s + 0.4, s + 0.5, s + 0.6, s + 0.7);
    }
    for _ in 0..iters {
        for v in x.iter_mut() {
            *v = _mm256_fmadd_ps(*v, m, c);
        }
    }
    let mut acc = _mm256_setzero_ps();
    for v in x {
        acc = _mm256_add_ps(acc, v);
    }
    let h = _mm256_hadd_ps(acc, acc);
    let h = _mm256_hadd_ps(h, h);
    _mm256_cvtss_f32(_mm256_add_ps(h, _mm256_permute2f128_ps(h, h, 1)))
}

/// `fma_chains` with 16-lane registers, for a CPU with AVX-512F (the
/// width `guidec::policy`'s large products use there).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fma_chains_512(iters: u64, seed: f32) -> f32 {
    use std::arch::x86_64::*;
    let m = _mm512_set1_ps(0.999_999_9);
    let c = _mm512_set1_ps(1e-7);
    let mut x = [_mm512_setzero_ps(); 12];
    for (i, v) in x.iter_mut().enumerate() {
        let s = seed + i as f32;
        let lanes: [f32; 16] = std::array::from_fn(|l| s + 0.1 * l as f32);
        // SAFETY: `lanes` holds the 16 values read
        *v = unsafe { _mm512_loadu_ps(lanes.as_ptr()) };
    }
    for _ in 0..iters {
        for v in x.iter_mut() {
            *v = _mm512_fmadd_ps(*v, m, c);
        }
    }
    let mut acc = _mm512_setzero_ps();
    for v in x {
        acc = _mm512_add_ps(acc, v);
    }
    _mm512_reduce_add_ps(acc)
}

/// FLOPs of one `fma_chains` iteration at `lanes` lanes.
const fn fma_chain_flops_per_iter(lanes: u64) -> u64 {
    12 * lanes * 2
}

/// The best of five timings of `fma_chains` (8 lanes) or
/// `fma_chains_512` (16) on `threads` threads at once, in GFLOP/s.
#[cfg(target_arch = "x86_64")]
fn fma_peak_gflops(threads: usize, lanes: u64) -> f64 {
    let iters = 20_000_000u64;
    let mut best = 0.0f64;
    for _ in 0..5 {
        let t0 = std::time::Instant::now();
        let sum: f32 = std::thread::scope(|s| {
            let hs: Vec<_> = (0..threads)
                // SAFETY: the caller detected AVX2 and FMA, and AVX-512F
                // for 16 lanes.
                .map(|t| {
                    s.spawn(move || unsafe {
                        if lanes == 16 {
                            fma_chains_512(black_box(iters), t as f32)
                        } else {
                            fma_chains(black_box(iters), t as f32)
                        }
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().expect("thread")).sum()
        });
        black_box(sum);
        let flops = (threads as u64 * iters * fma_chain_flops_per_iter(lanes)) as f64;
        best = best.max(flops / t0.elapsed().as_secs_f64() / 1e9);
    }
    best
}

/// The machine's ceiling for these updates, printed (not a criterion
/// measurement: a fixed protocol of five timings, about 2 s).
fn peak(_: &mut Criterion) {
    #[cfg(target_arch = "x86_64")]
    {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            eprintln!("peak: this CPU has no AVX2 + FMA; not measured");
            return;
        }
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let mut one = fma_peak_gflops(1, 8);
        let mut all = fma_peak_gflops(cores, 8);
        eprintln!("peak: fp32 FMA, 8 lanes, {one:.1} GFLOP/s on 1 thread, {all:.1} on {cores}");
        if is_x86_feature_detected!("avx512f") {
            // the large products of an update run at this width here
            one = fma_peak_gflops(1, 16);
            all = fma_peak_gflops(cores, 16);
            eprintln!("peak: fp32 FMA, 16 lanes (AVX-512F), {one:.1} GFLOP/s on 1 thread, {all:.1} on {cores}");
        }
        let obs = ObsVariant::Guided.len();
        for h in [256usize, 128] {
            let gflop = 2.0 * (update_macs_per_sample(obs, h) * 256) as f64 / 1e9;
            eprintln!(
                "peak: one G-SAC update at {h}-{h}, batch 256: at least {gflop:.3} GFLOP of matrix products, \
                 so at least {:.2} ms at the {cores}-thread peak ({:.2} ms at the 1-thread one)",
                gflop / all * 1e3,
                gflop / one * 1e3
            );
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    eprintln!("peak: measured on x86_64 only");
}

criterion_group!(benches, bench, peak);

fn main() {
    if std::env::var_os(guidec::cli::COMPUTE_THREADS_VAR).is_none() {
        // SAFETY: first thing in main, before criterion or candle starts
        // a thread, so none can read the environment while it changes;
        // `guidec train` sets it the same way (src/main.rs).
        unsafe { std::env::set_var(guidec::cli::COMPUTE_THREADS_VAR, "1") };
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
