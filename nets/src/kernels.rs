//! The elementwise loops of the training step, each compiled for AVX-512 (with the crate's
//! default `avx512` feature), AVX2 and the generic x86-64 target and chosen at run time by
//! the CPU (`multiversion`): the default
//! build targets SSE2, so without this every bias / ReLU pass, Adam step and Polyak
//! average ran 4 lanes wide on a CPU with 16. Every loop here is elementwise (or sums in a
//! fixed order per element), so each version gives the same bits. The `exp`, `tanh` and
//! `ln_positive` they use are polynomials defined here, so that the loops vectorise.

use multiversion::multiversion;

/// ln(2 pi) / 2, of the Gaussian log-density.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// `y[:, j] = relu(y[:, j] + bias)` for every column j of the column-major `y`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_bias_relu(y: &mut [f32], bias: &[f32]) {
    for col in y.chunks_exact_mut(bias.len()) {
        for (v, b) in col.iter_mut().zip(bias) {
            *v = (*v + b).max(0.0);
        }
    }
}

/// `y[:, j] += bias` for every column j of the column-major `y`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_bias(y: &mut [f32], bias: &[f32]) {
    for col in y.chunks_exact_mut(bias.len()) {
        for (v, b) in col.iter_mut().zip(bias) {
            *v += b;
        }
    }
}

/// `y[:, j] += shared[:, (first + j) mod P]` with `shared` holding P columns of
/// `y`'s height (a first-layer product shared by groups of columns).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_periodic_columns(y: &mut [f32], shared: &[f32], rows: usize, first: usize) {
    let period = shared.len() / rows;
    for (j, col) in y.chunks_exact_mut(rows).enumerate() {
        let p = (first + j) % period;
        for (v, q) in col.iter_mut().zip(&shared[p * rows..(p + 1) * rows]) {
            *v += q;
        }
    }
}

/// ReLU backward: `d *= (h > 0)` elementwise (branchless).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn relu_backward(d: &mut [f32], h: &[f32]) {
    for (d, &hv) in d.iter_mut().zip(h) {
        *d *= (hv > 0.0) as u8 as f32;
    }
}

/// `acc += sum_j x[:, j]` over the columns of the column-major `x` (a bias gradient),
/// summed column after column.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_column_sums(acc: &mut [f32], x: &[f32]) {
    for col in x.chunks_exact(acc.len()) {
        for (a, v) in acc.iter_mut().zip(col) {
            *a += v;
        }
    }
}

/// `a += b` elementwise.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_assign(a: &mut [f32], b: &[f32]) {
    for (a, b) in a.iter_mut().zip(b) {
        *a += b;
    }
}

/// `dst[:, j] += src[first..first + r, j]` for every column j, with `dst` of `r` rows and
/// `src` of `src_rows` (a block of rows of a gradient, e.g. the action's rows of a critic's
/// input gradient).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_row_block(dst: &mut [f32], r: usize, src: &[f32], src_rows: usize, first: usize) {
    for (d, s) in dst
        .chunks_exact_mut(r.max(1))
        .zip(src.chunks_exact(src_rows.max(1)))
    {
        for (d, s) in d.iter_mut().zip(&s[first..first + r]) {
            *d += s;
        }
    }
}

/// Polyak averaging: `target += tau * (online - target)`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn polyak(target: &mut [f32], online: &[f32], tau: f32) {
    for (t, o) in target.iter_mut().zip(online) {
        *t += tau * (o - *t);
    }
}

/// The moments and parameters of one Adam step (see [`crate::Adam::step`]), with the
/// moments flushed to 0 below the normal range. Why: moments of parameters whose gradients
/// vanish decay into subnormal floats, which this CPU computes with slow microcode (measured
/// on the Skew-Fit VAE, Adam then took 43% of a training step and the step ran 2x slower);
/// the flush changes the update by less than 1e-38 relative to the moments (PyTorch keeps
/// them; the difference is invisible).
#[allow(clippy::too_many_arguments)]
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn adam_update(
    params: &mut [f32],
    grads: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    (b1, b2, eps): (f32, f32, f32),
    step_size: f32,
    bc2_sqrt: f32,
) {
    let flush = |x: f32| if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x };
    for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
        *m = flush(b1 * *m + (1.0 - b1) * g);
        *v = flush(b2 * *v + (1.0 - b2) * g * g);
        *p -= step_size * *m / (v.sqrt() / bc2_sqrt + eps);
    }
}

/// Standard Laplace noise from 32 random bits each: bit 0 is the sign, bits 8..32 give
/// u in (0, 1) (never 0), and the magnitude is -ln u ~ Exp(1).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn standard_laplace(bits: &[u32], out: &mut [f32]) {
    for (o, &r) in out.iter_mut().zip(bits) {
        let u = ((r >> 8) as f32 + 0.5) * (1.0 / (1u32 << 24) as f32);
        let e = -ln_positive(u);
        *o = if r & 1 == 1 { e } else { -e };
    }
}

/// Standard normal noise from 32 random bits each, by inversion (vectorised: rand_distr's
/// ziggurat, one call per element, took 7 ns a value, two draws 0.6% of a two-thread RIS
/// update): bit 0 is the sign and bits 8..32 give u in (0, 1] as in [`standard_laplace`],
/// the probability of a larger magnitude, so |z| = sqrt(2) erfinv(1 - u). The erfinv is
/// M. Giles' single-precision approximation ("Approximating the erfinv function", GPU
/// Computing Gems Jade, 2011), with its (1 - y)(1 + y) written as u (2 - u) so that the
/// tail keeps its precision: within 1e-5 relative of the exact quantile (tested); the
/// largest magnitude is 5.6 (P(|z| > 5.6) = 2e-8).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn standard_normal(bits: &[u32], out: &mut [f32]) {
    for (o, &r) in out.iter_mut().zip(bits) {
        *o = standard_normal_of(r);
    }
}

/// One value of [`standard_normal`].
#[inline(always)]
pub fn standard_normal_of(r: u32) -> f32 {
    let u = ((r >> 8) as f32 + 0.5) * (1.0 / (1u32 << 24) as f32);
    let w = -ln_positive(u * (2.0 - u));
    // The central branch (w < 5, |z| < 2.9) and the tail's, both computed so that the
    // loop has no branch.
    let c = w - 2.5;
    let mut p = 2.810_226_4e-8;
    for k in [
        3.432_739_4e-7,
        -3.523_387_7e-6,
        -4.391_506_5e-6,
        2.185_808_7e-4,
        -1.253_725e-3,
        -4.177_681_6e-3,
        2.466_407_3e-1,
        1.501_409_4,
    ] {
        p = p * c + k;
    }
    let t = w.sqrt() - 3.0;
    let mut q = -2.002_142_6e-4;
    for k in [
        1.009_505_6e-4,
        1.349_343_2e-3,
        -3.673_428_4e-3,
        5.739_507_7e-3,
        -7.622_461_3e-3,
        9.438_870_5e-3,
        1.001_674,
        2.832_976_8,
    ] {
        q = q * t + k;
    }
    let z = if w < 5.0 { p } else { q } * (1.0 - u) * std::f32::consts::SQRT_2;
    if r & 1 == 1 {
        z
    } else {
        -z
    }
}

/// `x[:, c] = loc[:, (first + c) mod B] + scale[:, (first + c) mod B] * x[:, c]` for the
/// column-major `x` with `d` rows and `loc`, `scale` of B columns.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn shift_and_scale_columns(x: &mut [f32], loc: &[f32], scale: &[f32], d: usize, first: usize) {
    let b = loc.len() / d;
    for (c, col) in x.chunks_exact_mut(d).enumerate() {
        let j = (first + c) % b;
        let (l, s) = (&loc[j * d..(j + 1) * d], &scale[j * d..(j + 1) * d]);
        for ((v, l), s) in col.iter_mut().zip(l).zip(s) {
            *v = l + s * *v;
        }
    }
}

/// ln x for positive normal x (no NaN / infinity / subnormal handling), written so that
/// loops over it vectorise (libm's `logf` is a call per element): Cephes' `logf`, x = m 2^e
/// with m in [sqrt(1/2), sqrt(2)) and a degree-9 polynomial in m - 1; within 2 ulp of
/// `f32::ln` (tested).
#[inline(always)]
pub fn ln_positive(x: f32) -> f32 {
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let bits = x.to_bits();
    // x = f 2^e with f in [0.5, 1).
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let f = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let m = if f < SQRT_HALF {
        e -= 1;
        f + f - 1.0
    } else {
        f - 1.0
    };
    let e = e as f32;
    let z = m * m;
    let mut p = 7.037_683_6e-2;
    for c in [
        -1.151_461e-1,
        1.167_699_9e-1,
        -1.242_014_1e-1,
        1.424_932_3e-1,
        -1.666_805_8e-1,
        2.000_071_5e-1,
        -2.499_999_4e-1,
        3.333_333e-1,
    ] {
        p = p * m + c;
    }
    let mut y = p * m * z;
    y += -2.121_944_4e-4 * e;
    y += -0.5 * z;
    m + y + 0.693_359_4 * e
}

/// e^x, vectorisable (Cephes' `expf`: x = n ln 2 + r, |r| <= ln 2 / 2, a degree-7
/// polynomial in r, times 2^n). Inputs are clamped to [-87, 88] (results 1.6e-38 ..
/// 1.7e38: normal floats, never 0 or infinity). Within 2 ulp of `f32::exp` there (tested).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = (x * std::f32::consts::LOG2_E + 0.5).floor();
    // ln 2 in two parts, so that n * ln 2 is exact enough.
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4;
    for c in [
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        5.0e-1,
    ] {
        p = p * r + c;
    }
    let y = p * r * r + r + 1.0;
    // 2^n from the bits of n + 127 + 1.5 2^23, whose low mantissa bits hold the integer
    // n + 127 (in 1 ..= 254 here): `n as i32` would be a saturating conversion, which the
    // compiler does lane by lane (measured: 8 of the 9 us of a 31 x 256 Laplace head).
    let biased = n + (127.0 + 12_582_912.0);
    y * f32::from_bits(biased.to_bits() << 23)
}

/// tanh x, vectorisable (Cephes' `tanhf`: an odd polynomial below |x| = 0.625, else
/// 1 - 2 / (e^{2|x|} + 1) with the sign of x). Within 2 ulp of `f32::tanh` (tested).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let z = x.abs();
    let big = 1.0 - 2.0 / (exp(2.0 * z) + 1.0);
    let zz = x * x;
    let mut p = -5.704_988_7e-3;
    for c in [2.063_909e-2, -5.373_971_6e-2, 1.333_144_2e-1, -3.333_328e-1] {
        p = p * zz + c;
    }
    let small = p * zz * x + x;
    if z < 0.625 {
        small
    } else {
        big.copysign(x)
    }
}

/// A location-scale head's parameters (the Gaussian policy's, the Laplace subgoal policy's)
/// from a network output of `2A`-row columns (location rows, then raw log-scale rows):
/// `loc`, `log_scale = clamp(raw, lo, hi)`, `scale = e^log_scale`, each `A x B`, and
/// `inside = 1` where `lo < raw < hi` (the clamp passes gradient), else 0.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn location_scale_params(
    net_out: &[f32],
    a: usize,
    (lo, hi): (f32, f32),
    (loc, log_scale, scale): (&mut [f32], &mut [f32], &mut [f32]),
    inside: &mut [f32],
) {
    // Split the columns first, then one pass over all the log-scales: a per-column loop of
    // a (8 for the ant's actions) elements would leave most of a 16-lane vector empty.
    let halves = loc.chunks_exact_mut(a).zip(log_scale.chunks_exact_mut(a));
    for (col, (l, ls)) in net_out.chunks_exact(2 * a).zip(halves) {
        l.copy_from_slice(&col[..a]);
        ls.copy_from_slice(&col[a..]);
    }
    for ((ls, sc), ins) in log_scale.iter_mut().zip(scale.iter_mut()).zip(inside) {
        let raw = *ls;
        *ls = raw.clamp(lo, hi);
        *sc = exp(*ls);
        *ins = (raw > lo && raw < hi) as u8 as f32;
    }
}

/// Each element's term of a diagonal Gaussian's log-density at `x` (without the constant
/// ln(2 pi) / 2): `out = -z^2 / 2 - log_std`, `z = (x - mean) / std` (as `(x - mean) *
/// (1 / std)`, the operations of [`add_scaled_gaussian_scores`]).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn gaussian_log_terms(
    x: &[f32],
    (mean, std, log_std): (&[f32], &[f32], &[f32]),
    out: &mut [f32],
) {
    let params = mean.iter().zip(std).zip(log_std);
    for ((o, &x), ((&m, &s), &ls)) in out.iter_mut().zip(x).zip(params) {
        let z = (x - m) * (1.0 / s);
        *o = -0.5 * z * z - ls;
    }
}

/// `d += scale_j (x - mean) / std^2` elementwise (as `(x - mean) * (1 / std) * (1 / std)`),
/// `scale_j` the scale of column j of the column-major blocks (`rows` rows): the gradient
/// in x of a Gaussian's -log-density, weighted per column.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_scaled_gaussian_scores(
    d: &mut [f32],
    x: &[f32],
    (mean, std): (&[f32], &[f32]),
    scale: &[f32],
    rows: usize,
) {
    let columns = d
        .chunks_exact_mut(rows)
        .zip(x.chunks_exact(rows))
        .zip(mean.chunks_exact(rows).zip(std.chunks_exact(rows)));
    for (((d, x), (mean, std)), &c) in columns.zip(scale) {
        for (d, (&x, (&m, &s))) in d.iter_mut().zip(x.iter().zip(mean.iter().zip(std))) {
            let inv = 1.0 / s;
            *d += c * ((x - m) * inv * inv);
        }
    }
}

/// Each element's term of a diagonal Laplace log-density at `x`:
/// `out = -ln 2 - log_scale - |x - loc| / scale`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn laplace_log_terms(
    x: &[f32],
    (loc, log_scale, scale): (&[f32], &[f32], &[f32]),
    out: &mut [f32],
) {
    let params = loc.iter().zip(log_scale).zip(scale);
    for ((o, &x), ((&l, &ls), &s)) in out.iter_mut().zip(x).zip(params) {
        *o = -std::f32::consts::LN_2 - ls - (x - l).abs() / s;
    }
}

/// The gradient of `sum_j c_j log p(x_j)` for diagonal Laplace densities (`d`-row columns
/// of `x`, `loc`, `scale` and the clamp mask `inside`) in the head's network output, whose
/// `2d`-row column j takes d/dloc = c_j sign(x - loc) / scale (0 at x = loc), then
/// d/dlog_scale = c_j (|x - loc| / scale - 1) where `inside`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn laplace_log_prob_grad(
    x: &[f32],
    (loc, scale, inside): (&[f32], &[f32], &[f32]),
    c: &[f32],
    d: usize,
    d_net_out: &mut [f32],
) {
    let params = loc
        .chunks_exact(d)
        .zip(scale.chunks_exact(d).zip(inside.chunks_exact(d)));
    let outs = d_net_out.chunks_exact_mut(2 * d).zip(c);
    for (((out, &cj), x), (loc, (scale, inside))) in outs.zip(x.chunks_exact(d)).zip(params) {
        let (d_loc, d_log_scale) = out.split_at_mut(d);
        let columns = x.iter().zip(loc).zip(scale.iter().zip(inside));
        for ((dl, dls), ((&x, &l), (&s, &m))) in d_loc.iter_mut().zip(d_log_scale).zip(columns) {
            let diff = x - l;
            let inv = 1.0 / s;
            *dl = cj * diff.signum() * inv * (diff != 0.0) as u8 as f32;
            *dls = cj * (diff.abs() * inv - 1.0) * m;
        }
    }
}

/// `out[j] = ((0 + x[0, j]) + x[1, j]) + ...`, each column of the column-major `x` (`rows`
/// rows) summed in row order, eight columns at a time so that their sums overlap (one
/// column's chain of additions is latency-bound).
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn column_sums(x: &[f32], rows: usize, out: &mut [f32]) {
    const GROUP: usize = 8;
    let rows = rows.max(1);
    let mut groups = out.chunks_exact_mut(GROUP);
    let mut blocks = x.chunks_exact(GROUP * rows);
    for (o, block) in (&mut groups).zip(&mut blocks) {
        let mut acc = [0.0f32; GROUP];
        for i in 0..rows {
            for (c, a) in acc.iter_mut().enumerate() {
                *a += block[c * rows + i];
            }
        }
        o.copy_from_slice(&acc);
    }
    for (o, col) in groups
        .into_remainder()
        .iter_mut()
        .zip(blocks.remainder().chunks_exact(rows))
    {
        *o = col.iter().fold(0.0, |sum, v| sum + v);
    }
}

/// Each element's term of the log-density of a pre-tanh Gaussian sample `u = mean + std
/// * noise` given its noise: `out = -noise^2 / 2 - log_std - ln(2 pi) / 2`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn gaussian_noise_log_terms(noise: &[f32], log_std: &[f32], out: &mut [f32]) {
    for ((o, &e), &ls) in out.iter_mut().zip(noise).zip(log_std) {
        *o = -0.5 * e * e - ls - HALF_LN_2PI;
    }
}

/// The partial derivatives of `c log N(u; mean, std)` at `u = mean + std * noise`:
/// `d_u += c (-noise / std)` and, with u held fixed, `d_mean = c (noise / std)`,
/// `d_log_std = c (noise^2 - 1)`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn gaussian_log_density_partials(
    (noise, std): (&[f32], &[f32]),
    c: f32,
    (d_u, d_mean, d_log_std): (&mut [f32], &mut [f32], &mut [f32]),
) {
    let outs = d_u
        .iter_mut()
        .zip(d_mean.iter_mut())
        .zip(d_log_std.iter_mut());
    for (((du, dm), dls), (&e, &s)) in outs.zip(noise.iter().zip(std)) {
        *du += c * (-e / s);
        *dm = c * (e / s);
        *dls = c * (e * e - 1.0);
    }
}

/// Back through `action = tanh(u)`: `d_u += d_action (1 - action^2)`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn add_tanh_backward(d_u: &mut [f32], d_action: &[f32], action: &[f32]) {
    for ((du, &da), &t) in d_u.iter_mut().zip(d_action).zip(action) {
        *du += da * (1.0 - t * t);
    }
}

/// The gradient in a location-scale head's network output (`2a`-row columns: the means,
/// then the raw log-stds) from the partials of a loss in the sample `u = mean + std *
/// noise` (`d_u`) and, with u held fixed, in the parameters (`d_mean`, `d_log_std`):
/// `du + d_mean`, then `(du std noise + d_log_std) inside` (`inside` = 0 where the log-std
/// is clamped). All inputs `a x B`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn location_scale_grad(
    (d_u, d_mean, d_log_std): (&[f32], &[f32], &[f32]),
    (std, noise, inside): (&[f32], &[f32], &[f32]),
    a: usize,
    d_net_out: &mut [f32],
) {
    let a = a.max(1);
    let partials = d_u
        .chunks_exact(a)
        .zip(d_mean.chunks_exact(a))
        .zip(d_log_std.chunks_exact(a));
    let params = std
        .chunks_exact(a)
        .zip(noise.chunks_exact(a))
        .zip(inside.chunks_exact(a));
    for (out, (((du, dm), dls), ((s, e), m))) in
        d_net_out.chunks_exact_mut(2 * a).zip(partials.zip(params))
    {
        let (d_loc, d_raw) = out.split_at_mut(a);
        for i in 0..a {
            d_loc[i] = du[i] + dm[i];
            d_raw[i] = (du[i] * s[i] * e[i] + dls[i]) * m[i];
        }
    }
}

/// The reparameterised tanh-Gaussian sample, elementwise: `u = mean + std * noise`,
/// `action = tanh(u)`, and each element's term of log pi(action):
/// `-noise^2 / 2 - log_std - ln(2 pi) / 2 - ln(1 - action^2 + tanh_eps)`.
#[allow(clippy::too_many_arguments)]
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn tanh_gaussian_sample(
    (mean, log_std, std): (&[f32], &[f32], &[f32]),
    noise: &[f32],
    tanh_eps: f32,
    u: &mut [f32],
    action: &mut [f32],
    log_terms: &mut [f32],
) {
    let params = mean.iter().zip(log_std).zip(std).zip(noise);
    let outs = u
        .iter_mut()
        .zip(action.iter_mut())
        .zip(log_terms.iter_mut());
    for ((((m, ls), sd), e), ((u, a), t)) in params.zip(outs) {
        *u = m + sd * e;
        *a = tanh(*u);
        *t = -0.5 * e * e - ls - HALF_LN_2PI - ln_positive(1.0 - *a * *a + tanh_eps);
    }
}

/// `action[:, j] = tanh(mean[:, j])` with the means the first `A` rows of each `2A`-row
/// column of `net_out`.
#[cfg_attr(feature = "avx512", multiversion(targets = "simd"))]
#[cfg_attr(not(feature = "avx512"), multiversion(targets("x86_64+avx2+fma")))]
pub fn tanh_of_means(net_out: &[f32], action: &mut [f32], a: usize) {
    for (col, act) in net_out.chunks_exact(2 * a).zip(action.chunks_exact_mut(a)) {
        for (y, &m) in act.iter_mut().zip(&col[..a]) {
            *y = tanh(m);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-2.0..2.0)).collect()
    }

    /// The dispatched (here AVX-512 or AVX2) versions give the bits of the plain loops.
    #[test]
    fn dispatched_kernels_match_scalar_loops_bit_for_bit() {
        let (rows, cols) = (37, 11); // odd sizes: vector bodies and scalar tails both run
        let bias = random(rows, 1);
        let y0 = random(rows * cols, 2);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();

        let mut y = y0.clone();
        add_bias_relu(&mut y, &bias);
        let want: Vec<f32> = (0..rows * cols)
            .map(|i| (y0[i] + bias[i % rows]).max(0.0))
            .collect();
        assert_eq!(bits(&y), bits(&want), "add_bias_relu");

        let mut sums = random(rows, 3);
        let mut want = sums.clone();
        add_column_sums(&mut sums, &y0);
        for j in 0..cols {
            for i in 0..rows {
                want[i] += y0[j * rows + i];
            }
        }
        assert_eq!(bits(&sums), bits(&want), "add_column_sums");

        let (mean, noise, log_std) = (random(101, 8), random(101, 9), random(101, 10));
        let std: Vec<f32> = log_std.iter().map(|&l| exp(l)).collect();
        let (mut u, mut act, mut terms) = (vec![0.0; 101], vec![0.0; 101], vec![0.0; 101]);
        tanh_gaussian_sample(
            (&mean, &log_std, &std),
            &noise,
            1e-6,
            &mut u,
            &mut act,
            &mut terms,
        );
        for i in 0..101 {
            let ui = mean[i] + std[i] * noise[i];
            let ai = tanh(ui);
            let ti = -0.5 * noise[i] * noise[i]
                - log_std[i]
                - HALF_LN_2PI
                - ln_positive(1.0 - ai * ai + 1e-6);
            assert_eq!(
                (u[i].to_bits(), act[i].to_bits(), terms[i].to_bits()),
                (ui.to_bits(), ai.to_bits(), ti.to_bits()),
                "tanh_gaussian_sample at {i}"
            );
        }

        // The Laplace head's log-density terms and gradient, 37-row columns (x = loc once,
        // log-scales clamped in some columns).
        let (loc, log_scale) = (random(rows * cols, 16), random(rows * cols, 17));
        let mut x = random(rows * cols, 18);
        x[5] = loc[5];
        let scale: Vec<f32> = log_scale.iter().map(|&l| exp(l)).collect();
        let inside: Vec<f32> = (0..rows * cols)
            .map(|i| (i % 5 != 0) as u8 as f32)
            .collect();
        let mut terms = vec![0.0; rows * cols];
        laplace_log_terms(&x, (&loc, &log_scale, &scale), &mut terms);
        let c = random(cols, 19);
        let mut grad = vec![0.0; 2 * rows * cols];
        laplace_log_prob_grad(&x, (&loc, &scale, &inside), &c, rows, &mut grad);
        for i in 0..rows * cols {
            let (j, k) = (i / rows, i % rows);
            let diff = x[i] - loc[i];
            let want = [
                -std::f32::consts::LN_2 - log_scale[i] - diff.abs() / scale[i],
                c[j] * diff.signum() * (1.0 / scale[i]) * (diff != 0.0) as u8 as f32,
                c[j] * (diff.abs() * (1.0 / scale[i]) - 1.0) * inside[i],
            ];
            let got = [
                terms[i],
                grad[j * 2 * rows + k],
                grad[j * 2 * rows + rows + k],
            ];
            assert_eq!(
                got.map(f32::to_bits),
                want.map(f32::to_bits),
                "laplace at {i}"
            );
        }
        assert_eq!(grad[5], 0.0, "no location gradient where x = loc");

        // A block of rows (rows 3..8 of each 37-row column) added into a 5-row matrix.
        let mut block = random(5 * cols, 25);
        let mut want = block.clone();
        add_row_block(&mut block, 5, &y0, rows, 3);
        for j in 0..cols {
            for k in 0..5 {
                want[j * 5 + k] += y0[j * rows + 3 + k];
            }
        }
        assert_eq!(bits(&block), bits(&want), "add_row_block");

        // Column sums in row order: one group of eight columns and a remainder of three.
        let mut sums = vec![0.0; cols];
        column_sums(&y0, rows, &mut sums);
        for (j, s) in sums.iter().enumerate() {
            let want = y0[j * rows..(j + 1) * rows].iter().fold(0.0, |a, v| a + v);
            assert_eq!(s.to_bits(), want.to_bits(), "column_sums at {j}");
        }

        // The Gaussian head's partials and gradient (37-row columns).
        let n = rows * cols;
        let (e, ls, da) = (random(n, 20), random(n, 21), random(n, 22));
        let sd: Vec<f32> = ls.iter().map(|&l| exp(l)).collect();
        let act: Vec<f32> = e.iter().map(|&x| tanh(x)).collect();
        let mut terms = vec![0.0; n];
        gaussian_noise_log_terms(&e, &ls, &mut terms);
        let (du0, inside) = (
            random(n, 23),
            random(n, 24)
                .iter()
                .map(|&v| (v > 0.0) as u8 as f32)
                .collect::<Vec<f32>>(),
        );
        let (mut du, mut dm, mut dls) = (du0.clone(), vec![0.0; n], vec![0.0; n]);
        gaussian_log_density_partials((&e, &sd), 0.3, (&mut du, &mut dm, &mut dls));
        let mut du_tanh = du0.clone();
        add_tanh_backward(&mut du_tanh, &da, &act);
        let mut grad = vec![0.0; 2 * n];
        location_scale_grad((&du0, &dm, &dls), (&sd, &e, &inside), rows, &mut grad);
        for i in 0..n {
            let (j, k) = (i / rows, i % rows);
            let want = [
                -0.5 * e[i] * e[i] - ls[i] - HALF_LN_2PI,
                du0[i] + 0.3 * (-e[i] / sd[i]),
                0.3 * (e[i] / sd[i]),
                0.3 * (e[i] * e[i] - 1.0),
                du0[i] + da[i] * (1.0 - act[i] * act[i]),
                du0[i] + dm[i],
                (du0[i] * sd[i] * e[i] + dls[i]) * inside[i],
            ];
            let got = [
                terms[i],
                du[i],
                dm[i],
                dls[i],
                du_tanh[i],
                grad[j * 2 * rows + k],
                grad[j * 2 * rows + rows + k],
            ];
            assert_eq!(
                got.map(f32::to_bits),
                want.map(f32::to_bits),
                "gaussian head at {i}"
            );
        }

        // The samplers, over every sign and a spread of magnitudes (37 x 11 values).
        let random_bits: Vec<u32> = (0..rows as u32 * cols as u32)
            .map(|i| i.wrapping_mul(0x9e37_79b9) ^ (i >> 3))
            .collect();
        let mut z = vec![0.0; random_bits.len()];
        standard_normal(&random_bits, &mut z);
        let want: Vec<f32> = random_bits.iter().map(|&r| standard_normal_of(r)).collect();
        assert_eq!(bits(&z), bits(&want), "standard_normal");

        let n = 1001;
        let (p0, g, m0, v0) = (random(n, 4), random(n, 5), random(n, 6), random(n, 7));
        let v0: Vec<f32> = v0.iter().map(|x| x * x).collect();
        let (mut p, mut m, mut v) = (p0.clone(), m0.clone(), v0.clone());
        let h = (0.9, 0.999, 1e-8);
        adam_update(&mut p, &g, &mut m, &mut v, h, 0.01, 0.3);
        for i in 0..n {
            let mi = h.0 * m0[i] + (1.0 - h.0) * g[i];
            let vi = h.1 * v0[i] + (1.0 - h.1) * g[i] * g[i];
            let pi = p0[i] - 0.01 * mi / (vi.sqrt() / 0.3 + h.2);
            assert_eq!(
                (p[i].to_bits(), m[i].to_bits(), v[i].to_bits()),
                (pi.to_bits(), mi.to_bits(), vi.to_bits()),
                "adam_update at {i}"
            );
        }

        // Head parameters: columns of [loc (a rows); raw log-scale (a rows)], a = 5.
        let (a, cols) = (5, 13);
        let out = random(2 * a * cols, 8);
        let (lo, hi) = (-1.0, 1.5); // random values lie in [-2, 2): both clamps are hit
        let mut p = [
            vec![0.0; a * cols],
            vec![0.0; a * cols],
            vec![0.0; a * cols],
        ];
        let mut inside = vec![0.0; a * cols];
        let [loc, log_scale, scale] = &mut p;
        location_scale_params(&out, a, (lo, hi), (loc, log_scale, scale), &mut inside);
        for c in 0..cols {
            for k in 0..a {
                let (i, raw) = (c * a + k, out[c * 2 * a + a + k]);
                let ls = raw.clamp(lo, hi);
                assert_eq!(
                    [loc[i], log_scale[i], scale[i], inside[i]].map(f32::to_bits),
                    [
                        out[c * 2 * a + k],
                        ls,
                        exp(ls),
                        (raw > lo && raw < hi) as u8 as f32
                    ]
                    .map(f32::to_bits),
                    "location_scale_params at row {k}, column {c}"
                );
            }
        }
        assert!(inside.contains(&0.0) && inside.contains(&1.0));

        // Gaussian log-density terms and per-column weighted scores, 7 rows x 13 columns.
        let (rows, cols) = (7, 13);
        let n = rows * cols;
        let (x, mean, log_std) = (random(n, 11), random(n, 12), random(n, 13));
        let std: Vec<f32> = log_std.iter().map(|&l| exp(l)).collect();
        let mut terms = vec![0.0; n];
        gaussian_log_terms(&x, (&mean, &std, &log_std), &mut terms);
        let (d0, scale) = (random(n, 14), random(cols, 15));
        let mut d = d0.clone();
        add_scaled_gaussian_scores(&mut d, &x, (&mean, &std), &scale, rows);
        for i in 0..n {
            let inv = 1.0 / std[i];
            let (z, g) = ((x[i] - mean[i]) * inv, (x[i] - mean[i]) * inv * inv);
            assert_eq!(
                [terms[i], d[i]].map(f32::to_bits),
                [-0.5 * z * z - log_std[i], d0[i] + scale[i / rows] * g].map(f32::to_bits),
                "gaussian kernels at {i}"
            );
        }
    }

    #[test]
    fn ln_is_within_two_ulp_of_std() {
        // Every u the Laplace sampler can produce has the form (k + 0.5) 2^-24; check a
        // dense sweep of them plus the extremes.
        let mut worst = 0u32;
        let ks = (0..1u32 << 24).step_by(97).chain([0, 1, (1 << 24) - 1]);
        let us = ks.map(|k| (k as f32 + 0.5) * (1.0 / (1u32 << 24) as f32));
        // And beyond 1 (the tanh correction's 1 - a^2 + 1e-6 reaches 1 + 1e-6).
        let beyond = (0..10_000).map(|i| 1.0 + i as f32 * 1e-3);
        for u in us.chain(beyond).chain([1.000_001, 1e-30, 1e30]) {
            worst = worst.max(ulps(ln_positive(u), u.ln()));
        }
        assert!(worst <= 2, "ln_positive off by {worst} ulp");
        assert_eq!(ln_positive(1.0), 0.0);
    }

    fn ulps(a: f32, b: f32) -> u32 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
    }

    #[test]
    fn exp_and_tanh_are_within_two_ulp_of_std() {
        let (mut worst_exp, mut worst_tanh) = (0, 0);
        for i in 0..=2_000_000 {
            // -87 .. 88 for exp, -10 .. 10 for tanh (both signs, zero, both branches).
            let x = -87.0 + 175.0 * i as f32 / 2e6;
            worst_exp = worst_exp.max(ulps(exp(x), x.exp()));
            let t = -10.0 + 20.0 * i as f32 / 2e6;
            worst_tanh = worst_tanh.max(ulps(tanh(t), t.tanh()));
        }
        for x in [
            0.0f32, 1e-30, -1e-30, 1e-8, 0.624_999, 0.625, -0.625, 30.0, -30.0,
        ] {
            worst_tanh = worst_tanh.max(ulps(tanh(x), x.tanh()));
        }
        assert!(worst_exp <= 2, "exp off by {worst_exp} ulp");
        assert!(worst_tanh <= 2, "tanh off by {worst_tanh} ulp");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(-1000.0) > 0.0 && exp(1000.0).is_finite());
    }

    #[test]
    fn standard_laplace_has_the_laplace_moments() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 400_000;
        let bits: Vec<u32> = (0..n).map(|_| rng.random()).collect();
        let mut x = vec![0.0; n];
        standard_laplace(&bits, &mut x);
        let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let abs = x.iter().map(|&v| v.abs() as f64).sum::<f64>() / n as f64;
        let var = x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / n as f64;
        // Laplace(0, 1): mean 0, E|x| = 1, variance 2 (standard errors ~0.002 / 0.0016 / 0.01).
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((abs - 1.0).abs() < 0.01, "E|x| {abs}");
        assert!((var - 2.0).abs() < 0.05, "variance {var}");
        let positive = x.iter().filter(|&&v| v > 0.0).count() as f64 / n as f64;
        assert!((positive - 0.5).abs() < 0.005, "P(x > 0) = {positive}");
    }

    /// The exact z with P(|Z| > z) = u, by Newton's method on the f64 erfc from z0.
    fn normal_tail_quantile(u: f64, z0: f64) -> f64 {
        let mut z = z0;
        for _ in 0..6 {
            let f = libm::erfc(z / std::f64::consts::SQRT_2) - u;
            let df = -(2.0 / std::f64::consts::PI).sqrt() * (-z * z / 2.0).exp();
            z -= f / df;
        }
        z
    }

    #[test]
    fn standard_normal_gives_the_normal_quantiles() {
        // Every u the sampler can draw has the form (k + 0.5) 2^-24 (bits 8..32 = k): a
        // dense sweep of k plus both ends, each with both signs (bit 0).
        let mut worst = 0.0f64;
        let ks = (0..1u32 << 24).step_by(89).chain([0, 1, 2, (1 << 24) - 2]);
        for k in ks {
            let u = ((k as f32 + 0.5) * (1.0 / (1u32 << 24) as f32)) as f64;
            let (neg, pos) = (standard_normal_of(k << 8), standard_normal_of(k << 8 | 1));
            assert_eq!(neg, -pos, "the sign bit only flips the sign, at k = {k}");
            let exact = normal_tail_quantile(u, pos as f64);
            let error = (pos as f64 - exact).abs();
            assert!(
                error <= 1e-5 * exact + 1e-6,
                "|z| = {pos} for P(|Z| > |z|) = {u}, exact {exact}"
            );
            worst = worst.max(error / exact.max(1e-3));
        }
        assert!(worst > 0.0, "the sweep compared something");
        // Known quantiles: P(|Z| > 1.959964) = 0.05, P(|Z| > 3.290527) = 0.001.
        let z_of = |u: f64| standard_normal_of((((u * (1u64 << 24) as f64) - 0.5) as u32) << 8 | 1);
        assert!((z_of(0.05) - 1.959_964).abs() < 1e-4, "{}", z_of(0.05));
        assert!((z_of(0.001) - 3.290_527).abs() < 2e-4, "{}", z_of(0.001));
        // The largest magnitude: k = 0.
        assert!((5.5..5.7).contains(&standard_normal_of(1)));
    }

    #[test]
    fn standard_normal_has_the_normal_moments() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let n = 400_000;
        let bits: Vec<u32> = (0..n).map(|_| rng.random()).collect();
        let mut x = vec![0.0; n];
        standard_normal(&bits, &mut x);
        let moment = |p: i32| x.iter().map(|&v| (v as f64).powi(p)).sum::<f64>() / n as f64;
        let abs = x.iter().map(|&v| v.abs() as f64).sum::<f64>() / n as f64;
        // N(0, 1): mean 0, variance 1, E|x| = sqrt(2 / pi), fourth moment 3 (standard errors
        // ~0.0016 / 0.0022 / 0.001 / 0.015).
        assert!(moment(1).abs() < 0.008, "mean {}", moment(1));
        assert!((moment(2) - 1.0).abs() < 0.012, "variance {}", moment(2));
        assert!((abs - 0.797_884_6).abs() < 0.005, "E|x| {abs}");
        assert!(
            (moment(4) - 3.0).abs() < 0.08,
            "fourth moment {}",
            moment(4)
        );
        let beyond_2 = x.iter().filter(|&&v| v.abs() > 2.0).count() as f64 / n as f64;
        assert!(
            (beyond_2 - 0.045_500).abs() < 0.0017,
            "P(|x| > 2) = {beyond_2}"
        );
        let positive = x.iter().filter(|&&v| v > 0.0).count() as f64 / n as f64;
        assert!((positive - 0.5).abs() < 0.005, "P(x > 0) = {positive}");
    }
}
