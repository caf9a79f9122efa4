//! Diagnostic: where a TVLG abstract loss comes from.
use marvel::dynamics::tvlg::Tvlg;
use marvel::learn::unknown::UnknownBenchmark;
use marvel::policy::Policy;
use marvel::spec::parse_property;
use marvel::verify::tvlg::{symbolic_rollout, tvlg_rollout_loss, Controller, LinearGaussianPolicy};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let bench = UnknownBenchmark::resolve(&args[1]).unwrap().unwrap();
    let policy = Policy::load(std::path::Path::new(&args[2])).unwrap();
    let model = Tvlg::load(std::path::Path::new(&args[3])).unwrap();
    let lg = LinearGaussianPolicy::from_policy(&policy).unwrap();
    println!(
        "K = {:?}\nk = {:?}\nsigma = {:?}",
        lg.gain.as_slice(),
        lg.bias.as_slice(),
        lg.log_std.map(|l| l.exp()).as_slice()
    );
    println!("model horizon {}", model.horizon());
    let real = |pf: &Policy| {
        let smp = bench.sample(pf, 200, 12345).unwrap();
        let unsafe_count = smp.episode_terminated.iter().filter(|x| **x).count();
        let mean_len = smp.episode_len.iter().sum::<usize>() as f64 / 200.0;
        let sat = smp.batch.actions.iter().filter(|a| a.abs() > 1.0).count() as f64
            / smp.batch.actions.len() as f64;
        format!("real: {unsafe_count}/200 rollouts leave phi_safe, mean safe length {mean_len:.1}, |a|>1 in {:.1}% of actions, return {:.1}", 100.0 * sat, smp.mean_return())
    };
    println!("{}", real(&policy));
    let n = bench.settings.coverage;
    let t = bench.horizon;
    let loss = |m: &Tvlg, p: &LinearGaussianPolicy, cov: f64, prop: &marvel::spec::Property| {
        let ro = symbolic_rollout(m, Controller::Policy(p), &bench.s0, cov, t);
        let l = tvlg_rollout_loss(&ro, t, prop, bench.reach.as_ref());
        (l, ro)
    };
    let mut no_sigma = model.clone();
    for s in &mut no_sigma.steps {
        s.sigma.fill(0.0);
    }
    let mut det = lg.clone();
    det.log_std.fill(f64::NEG_INFINITY);
    let safe = &bench.safe;
    let (full, ro) = loss(&model, &lg, n, safe);
    println!("full: {:?}", full);
    println!(
        "mean boxes only (n=0): {:?}",
        loss(&model, &lg, 0.0, safe).0
    );
    println!("no Sigma_t: {:?}", loss(&no_sigma, &lg, n, safe).0);
    println!("no policy noise: {:?}", loss(&model, &det, n, safe).0);
    fn flat(p: &marvel::spec::Property, out: &mut Vec<marvel::spec::Property>) {
        match p {
            marvel::spec::Property::And(v) => v.iter().for_each(|q| flat(q, out)),
            q => out.push(q.clone()),
        }
    }
    let mut atoms = Vec::new();
    flat(safe, &mut atoms);
    {
        for v in &bench.variables {
            let mine: Vec<marvel::spec::Property> = atoms
                .iter()
                .filter(|a| match a {
                    marvel::spec::Property::Atom(at) => {
                        let i = bench.variables.iter().position(|x| x == v).unwrap();
                        at.coeffs[i] != 0.0
                    }
                    _ => false,
                })
                .cloned()
                .collect();
            if mine.is_empty() {
                continue;
            }
            let p = marvel::spec::Property::And(mine);
            let f = loss(&model, &lg, n, &p).0.total;
            let m0 = loss(&model, &lg, 0.0, &p).0.total;
            let ns = loss(&no_sigma, &lg, n, &p).0.total;
            let np = loss(&model, &det, n, &p).0.total;
            println!(
                "  {v}: full {f:.4}  mean-only {m0:.4}  no-Sigma {ns:.4}  no-policy-noise {np:.4}"
            );
        }
    }
    let rollouts = model.steps.iter().map(|s| s.samples).max().unwrap_or(0);
    match marvel::learn::marvel_loop::fitted_lqr_policy(&bench, &model, rollouts, &lg.log_std) {
        Ok(lqr) => {
            println!(
                "fitted LQR K = {:?} k = {:?}",
                lqr.gain.as_slice(),
                lqr.bias.as_slice()
            );
            println!(
                "  its loss on this model: {:?}",
                loss(&model, &lqr, n, safe).0
            );
            println!("  {}", real(&marvel::learn::marvel_loop::policy_file(&lqr)));
            println!("  mean only: {:?}", loss(&model, &lqr, 0.0, safe).0.total);
            let mut d = lqr.clone();
            d.log_std.fill(f64::NEG_INFINITY);
            println!("  no policy noise: {:?}", loss(&model, &d, n, safe).0.total);
        }
        Err(e) => println!("fitted LQR: {e}"),
    }
    if std::env::var("LQR_SWEEP").is_ok() {
        let (nn, mm) = (model.state_dim, model.action_dim);
        let mut a = marvel::linalg::Matrix::zeros(nn, nn);
        let mut b = marvel::linalg::Matrix::zeros(nn, mm);
        let lead = model.steps.len().min(20);
        for st in &model.steps[..lead] {
            a += &st.a;
            b += &st.b;
        }
        let (a, b) = (a / lead as f64, b / lead as f64);
        for (hp, hv, r) in [
            (0.2, 1.0, 1.0),
            (0.1, 0.5, 1.0),
            (0.05, 0.5, 1.0),
            (0.1, 1.0, 4.0),
            (0.2, 2.0, 1.0),
            (0.05, 0.2, 1.0),
            (0.02, 0.2, 1.0),
        ] {
            let h = [1.0, hp, hp, hv, hv, hv];
            let q = marvel::linalg::Matrix::from_fn(nn, nn, |i, j| {
                if i == j {
                    1.0 / (h[i] * h[i])
                } else {
                    0.0
                }
            });
            let rr = marvel::linalg::Matrix::from_element(mm, mm, r);
            let k = marvel::learn::policy_init::lqr_gain(&a, &b, &q, &rr).unwrap();
            let pol = LinearGaussianPolicy {
                gain: -&k,
                bias: marvel::linalg::Vector::zeros(mm),
                log_std: marvel::linalg::Vector::from_element(mm, (0.05f64).ln()),
            };
            let l = loss(&model, &pol, n, safe).0.total;
            let l0 = loss(&model, &pol, 0.0, safe).0.total;
            println!(
                "LQR hp {hp} hv {hv} r {r}: K {:?} loss {l:.3} mean-only {l0:.3} {}",
                pol.gain
                    .as_slice()
                    .iter()
                    .map(|x| (x * 100.0).round() / 100.0)
                    .collect::<Vec<_>>(),
                real(&marvel::learn::marvel_loop::policy_file(&pol))
            );
        }
    }
    if std::env::var("CORNERS").is_ok() {
        use marvel::env::Env;
        use rand::{Rng, SeedableRng};
        let mut env = marvel::env::MujocoEnv::make("double-pendulum", None).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut pols: Vec<(&str, LinearGaussianPolicy)> = vec![("policy", lg.clone())];
        let rollouts = model.steps.iter().map(|s| s.samples).max().unwrap_or(0);
        if let Ok(l) =
            marvel::learn::marvel_loop::fitted_lqr_policy(&bench, &model, rollouts, &lg.log_std)
        {
            pols.push(("fitted LQR", l));
        }
        for (name, pol) in pols {
            let (mut bad_c, mut bad_u) = (0, 0);
            let total = 64 + 2000;
            for k in 0..total {
                let s0: Vec<f64> = (0..6)
                    .map(|i| {
                        let (l, h) = (bench.s0.lower[i], bench.s0.upper[i]);
                        if k < 64 {
                            if (k >> i) & 1 == 1 {
                                h
                            } else {
                                l
                            }
                        } else {
                            rng.gen_range(l..h)
                        }
                    })
                    .collect();
                env.reset(&mut rng).unwrap();
                env.data_mut().qpos_mut().copy_from_slice(&s0[..3]);
                env.data_mut().qvel_mut().copy_from_slice(&s0[3..]);
                env.data_mut().forward().unwrap();
                let mut st = vec![0.0; 6];
                let mut ok = true;
                for _ in 0..t {
                    env.verification_state(&mut st);
                    let u = (&pol.gain * marvel::linalg::Vector::from_column_slice(&st)
                        + &pol.bias)[0]
                        .clamp(-1.0, 1.0);
                    env.step(&[u]).unwrap();
                    env.verification_state(&mut st);
                    if !safe.holds(&st) {
                        ok = false;
                        break;
                    }
                }
                if !ok {
                    if k < 64 {
                        bad_c += 1
                    } else {
                        bad_u += 1
                    }
                }
            }
            println!("{name}: deterministic real rollouts from S0 leaving phi_safe: {bad_c}/64 corners, {bad_u}/2000 uniform in S0");
        }
    }
    if std::env::var("CEM").is_ok() {
        use marvel::env::Env;
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let mut env = marvel::env::MujocoEnv::make("double-pendulum", None).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut eval = |gain: &[f64]| -> (f64, usize) {
            let mut total = 0.0;
            let mut bad = 0;
            for k in 0..64 {
                let s0: Vec<f64> = (0..6)
                    .map(|i| {
                        if (k >> i) & 1 == 1 {
                            bench.s0.upper[i]
                        } else {
                            bench.s0.lower[i]
                        }
                    })
                    .collect();
                env.reset(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0))
                    .unwrap();
                env.data_mut().qpos_mut().copy_from_slice(&s0[..3]);
                env.data_mut().qvel_mut().copy_from_slice(&s0[3..]);
                env.data_mut().forward().unwrap();
                let mut st = vec![0.0; 6];
                let mut worst: f64 = 0.0;
                for _ in 0..t {
                    env.verification_state(&mut st);
                    let u: f64 = gain
                        .iter()
                        .zip(&st)
                        .map(|(a, b)| a * b)
                        .sum::<f64>()
                        .clamp(-1.0, 1.0);
                    env.step(&[u]).unwrap();
                    env.verification_state(&mut st);
                    let l = safe.loss(&st);
                    worst = worst.max(if l.is_finite() { l.min(10.0) } else { 10.0 });
                }
                total += worst;
                if worst > 0.0 {
                    bad += 1
                }
            }
            (total, bad)
        };
        let mut mean: Vec<f64> = lg.gain.iter().copied().collect();
        let mut sd = vec![2.0; 6];
        for g in 0..40 {
            let mut pop: Vec<(f64, usize, Vec<f64>)> = (0..40)
                .map(|_| {
                    let k: Vec<f64> = (0..6)
                        .map(|i| {
                            mean[i]
                                + sd[i] * {
                                    let z: f64 = rand_distr::StandardNormal.sample(&mut rng);
                                    z
                                }
                        })
                        .collect::<Vec<f64>>();
                    let (l, b) = eval(&k);
                    (l, b, k)
                })
                .collect();
            pop.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
            let elite = &pop[..8];
            for i in 0..6 {
                mean[i] = elite.iter().map(|e| e.2[i]).sum::<f64>() / 8.0;
                sd[i] = (elite
                    .iter()
                    .map(|e| (e.2[i] - mean[i]).powi(2))
                    .sum::<f64>()
                    / 8.0)
                    .sqrt()
                    + 0.05;
            }
            if g % 5 == 0 || pop[0].1 == 0 {
                println!(
                    "cem {g}: best corner loss {:.4}, {} of 64 corners unsafe, K {:?}",
                    pop[0].0,
                    pop[0].1,
                    pop[0]
                        .2
                        .iter()
                        .map(|x| (x * 100.0).round() / 100.0)
                        .collect::<Vec<_>>()
                );
            }
            if pop[0].1 == 0 {
                break;
            }
        }
    }
    // Adam on the loss over this fixed model from the current policy.
    let iters: usize = args.get(4).map(|a| a.parse().unwrap()).unwrap_or(0);
    let lr: f64 = args.get(5).map(|a| a.parse().unwrap()).unwrap_or(0.01);
    let mut p = lg.clone();
    let dim = p.gain.len() + 2 * p.bias.len();
    let (mut m1, mut m2) = (vec![0.0; dim], vec![0.0; dim]);
    let mut best = f64::INFINITY;
    for it in 0..iters {
        let (_, l, g) = marvel::verify::tvlg::rollout_loss_gradient(
            &model,
            &p,
            &bench.s0,
            n,
            t,
            safe,
            bench.reach.as_ref(),
        );
        if l.total < best {
            best = l.total;
            marvel::learn::marvel_loop::policy_file(&p)
                .save(std::path::Path::new("/tmp/mj6/adam_policy.json"))
                .unwrap();
        }
        if it % (iters / 20).max(1) == 0 || l.total == 0.0 {
            println!(
                "adam {it}: |g| {:.3e} loss {:.4} K {:?} sigma {:?}",
                g.flat().norm(),
                l.total,
                p.gain
                    .as_slice()
                    .iter()
                    .map(|x| (x * 100.0).round() / 100.0)
                    .collect::<Vec<_>>(),
                p.log_std.map(|x| x.exp()).as_slice()
            );
        }
        if l.total == 0.0 {
            break;
        }
        let gv = g.flat();
        let mut theta: Vec<f64> = p.gain.transpose().as_slice().to_vec();
        theta.extend(p.bias.iter());
        theta.extend(p.log_std.iter());
        for i in 0..dim {
            m1[i] = 0.9 * m1[i] + 0.1 * gv[i];
            m2[i] = 0.999 * m2[i] + 0.001 * gv[i] * gv[i];
            let mh = m1[i] / (1.0 - 0.9f64.powi(it as i32 + 1));
            let vh = m2[i] / (1.0 - 0.999f64.powi(it as i32 + 1));
            theta[i] -= lr * mh / (vh.sqrt() + 1e-8);
        }
        let (mm, nn) = p.gain.shape();
        p.gain = marvel::linalg::Matrix::from_fn(mm, nn, |i, j| theta[i * nn + j]);
        for j in 0..mm {
            p.bias[j] = theta[mm * nn + j];
            p.log_std[j] = theta[mm * nn + mm + j].max(-3.0);
        }
    }
    if iters > 0 {
        println!("adam best {best}");
    }
    let steps = ro.boxes.len();
    for tt in (0..steps.min(8)).chain((10..steps).step_by(10)) {
        let mb = &ro.mean_boxes[tt];
        let s: Vec<String> = (0..bench.state_dim)
            .map(|i| {
                format!(
                    "{}:[{:.3},{:.3}]+-{:.3}",
                    bench.variables[i],
                    mb.lower[i],
                    mb.upper[i],
                    n * ro.std[tt][i]
                )
            })
            .collect();
        println!("t={tt} {}", s.join(" "));
    }
}
