//! Levenberg–Marquardt least squares with a finite-difference Jacobian.
//!
//! Why our own: the problems are small (5–15 parameters, a few thousand
//! residuals, each residual vector one open-loop replay), the Jacobian has to
//! come from finite differences of a simulator anyway, and the maintained
//! Rust LM crates pull in nalgebra, which would add minutes to every cold CI
//! build for ~100 lines of textbook algorithm (Madsen, Nielsen & Tingleff,
//! "Methods for non-linear least squares problems", 2004, §3.2). The Jacobian
//! columns are independent replays and are computed on all cores.

/// Result of a fit.
#[derive(Debug, Clone)]
pub struct Fit {
    pub theta: Vec<f64>,
    pub residuals: Vec<f64>,
    /// Sum of squared residuals.
    pub ssr: f64,
    /// Jacobian at the optimum (row-major, residuals × parameters).
    pub jacobian: Vec<Vec<f64>>,
    pub iterations: usize,
}

/// Options of one fit.
#[derive(Debug, Clone, Copy)]
pub struct LmOptions {
    pub max_iterations: usize,
    /// Stop when the relative SSR improvement of an accepted step falls below this.
    pub tolerance: f64,
    /// Finite-difference step in θ.
    pub step: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        LmOptions {
            max_iterations: 40,
            tolerance: 1e-3,
            step: 1e-4,
        }
    }
}

fn ssr(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// Minimise ‖f(θ)‖² from `theta0`. `f` must return the same number of
/// residuals for every θ; non-finite residuals make a step rejected.
pub fn minimise<F>(f: &F, theta0: &[f64], opts: LmOptions) -> Fit
where
    F: Fn(&[f64]) -> Vec<f64> + Sync,
{
    let p = theta0.len();
    let mut theta = theta0.to_vec();
    let mut r = f(&theta);
    let mut cost = finite_ssr(&r);
    let mut jac = jacobian(f, &theta, &r, opts.step);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        iterations += 1;
        let (jtj, jtr) = normal_equations(&jac, &r, p);
        let mut improved = false;
        for _ in 0..12 {
            let mut a = jtj.clone();
            for i in 0..p {
                a[i][i] += lambda * jtj[i][i].max(1e-12);
            }
            let Some(delta) = solve(a, jtr.iter().map(|v| -v).collect()) else {
                lambda *= 10.0;
                continue;
            };
            let candidate: Vec<f64> = theta.iter().zip(&delta).map(|(t, d)| t + d).collect();
            let r_new = f(&candidate);
            let cost_new = finite_ssr(&r_new);
            if cost_new < cost {
                let rel = (cost - cost_new) / cost.max(1e-300);
                theta = candidate;
                r = r_new;
                cost = cost_new;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                if rel < opts.tolerance {
                    iterations = opts.max_iterations;
                }
                break;
            }
            lambda *= 4.0;
        }
        tracing::debug!(iterations, cost, lambda, improved, "lm iteration");
        if !improved {
            break;
        }
        jac = jacobian(f, &theta, &r, opts.step);
    }
    Fit {
        theta,
        ssr: cost,
        residuals: r,
        jacobian: jac,
        iterations,
    }
}

fn finite_ssr(r: &[f64]) -> f64 {
    let s = ssr(r);
    if s.is_finite() { s } else { f64::INFINITY }
}

/// Forward differences, one replay per column, spread over the available cores.
fn jacobian<F>(f: &F, theta: &[f64], r0: &[f64], step: f64) -> Vec<Vec<f64>>
where
    F: Fn(&[f64]) -> Vec<f64> + Sync,
{
    let p = theta.len();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(p.max(1));
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); p];
    std::thread::scope(|s| {
        let chunks: Vec<Vec<usize>> = (0..threads)
            .map(|t| (t..p).step_by(threads).collect())
            .collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|idx| {
                s.spawn(move || {
                    idx.into_iter()
                        .map(|j| {
                            let h = step * theta[j].abs().max(1.0);
                            let mut t = theta.to_vec();
                            t[j] += h;
                            let r = f(&t);
                            let col: Vec<f64> = r
                                .iter()
                                .zip(r0)
                                .map(|(a, b)| {
                                    let d = (a - b) / h;
                                    if d.is_finite() { d } else { 0.0 }
                                })
                                .collect();
                            (j, col)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            // A panicking replay is a bug in the model code; surface it.
            for (j, col) in h.join().expect("jacobian worker panicked") {
                columns[j] = col;
            }
        }
    });
    let n = r0.len();
    (0..n)
        .map(|i| {
            columns
                .iter()
                .map(|c| c.get(i).copied().unwrap_or(0.0))
                .collect()
        })
        .collect()
}

// Index loops read as the textbook's matrix algebra; iterator chains would not.
#[allow(clippy::needless_range_loop)]
fn normal_equations(jac: &[Vec<f64>], r: &[f64], p: usize) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut jtj = vec![vec![0.0; p]; p];
    let mut jtr = vec![0.0; p];
    for (row, ri) in jac.iter().zip(r) {
        if !ri.is_finite() {
            continue;
        }
        for a in 0..p {
            jtr[a] += row[a] * ri;
            for b in a..p {
                jtj[a][b] += row[a] * row[b];
            }
        }
    }
    for a in 0..p {
        for b in 0..a {
            jtj[a][b] = jtj[b][a];
        }
    }
    (jtj, jtr)
}

/// Gaussian elimination with partial pivoting; `None` when singular.
#[allow(clippy::needless_range_loop)]
pub fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-300 || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..n {
            let factor = a[row][col] / a[col][col];
            for k in col..n {
                a[row][k] -= factor * a[col][k];
            }
            b[row] -= factor * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Standard errors of θ: `sqrt(diag(σ²·(JᵀJ)⁻¹)) · sqrt(inflation)`, with
/// σ² = SSR/(n − p). `inflation` (≥ 1) corrects for correlated residuals.
/// Correlation matrix of the estimates (from the same normal equations as the
/// standard errors); NaN where a direction is not identified at all.
pub fn correlations(fit: &Fit) -> Vec<Vec<f64>> {
    let p = fit.theta.len();
    let (mut jtj, _) = normal_equations(&fit.jacobian, &fit.residuals, p);
    for (i, row) in jtj.iter_mut().enumerate() {
        row[i] += 1e-10 * row[i].abs().max(1e-12);
    }
    let cols: Vec<Option<Vec<f64>>> = (0..p)
        .map(|j| {
            let mut e = vec![0.0; p];
            e[j] = 1.0;
            solve(jtj.clone(), e)
        })
        .collect();
    let var = |i: usize| cols[i].as_ref().map_or(f64::NAN, |c| c[i]);
    (0..p)
        .map(|i| {
            (0..p)
                .map(|j| {
                    let cov = cols[j].as_ref().map_or(f64::NAN, |c| c[i]);
                    let d = (var(i) * var(j)).sqrt();
                    if d > 0.0 {
                        (cov / d).clamp(-1.0, 1.0)
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        })
        .collect()
}

pub fn standard_errors(fit: &Fit, inflation: f64) -> Vec<f64> {
    let p = fit.theta.len();
    let n = fit.residuals.len();
    let (mut jtj, _) = normal_equations(&fit.jacobian, &fit.residuals, p);
    // A whisper of ridge keeps an unidentifiable direction (a parameter at the
    // edge of its range) from turning the whole inverse into noise.
    for (i, row) in jtj.iter_mut().enumerate() {
        row[i] += 1e-10 * row[i].abs().max(1e-12);
    }
    let sigma2 = fit.ssr / (n.saturating_sub(p).max(1)) as f64;
    (0..p)
        .map(|j| {
            let mut e = vec![0.0; p];
            e[j] = 1.0;
            solve(jtj.clone(), e)
                .filter(|col| col[j] > 0.0)
                .map_or(f64::NAN, |col| {
                    (col[j] * sigma2 * inflation.max(1.0)).sqrt()
                })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_an_exponential_decay_and_reports_sensible_errors() {
        let t: Vec<f64> = (0..200).map(|k| k as f64 * 0.1).collect();
        // Deterministic "noise" so the test is exact.
        let y: Vec<f64> = t
            .iter()
            .enumerate()
            .map(|(k, t)| 3.0 * (-t / 4.0).exp() + 1.0 + 0.01 * ((k * 7919) % 13) as f64 / 13.0)
            .collect();
        let f = |th: &[f64]| -> Vec<f64> {
            t.iter()
                .zip(&y)
                .map(|(t, y)| th[0] * (-t / th[1].exp()).exp() + th[2] - y)
                .collect()
        };
        let fit = minimise(&f, &[1.0, 0.0, 0.0], LmOptions::default());
        assert!((fit.theta[0] - 3.0).abs() < 0.02, "{:?}", fit.theta);
        assert!((fit.theta[1].exp() - 4.0).abs() < 0.05, "{:?}", fit.theta);
        let se = standard_errors(&fit, 1.0);
        assert!(
            se.iter().all(|s| s.is_finite() && *s > 0.0 && *s < 0.1),
            "{se:?}"
        );
    }

    #[test]
    fn singular_systems_are_reported_not_divided() {
        assert!(solve(vec![vec![1.0, 2.0], vec![2.0, 4.0]], vec![1.0, 1.0]).is_none());
        let x = solve(vec![vec![2.0, 1.0], vec![1.0, 3.0]], vec![3.0, 5.0]).unwrap();
        assert!((x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12);
    }
}
