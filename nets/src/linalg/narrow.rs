//! Products with 4 to 16 output rows and an untransposed left operand: the output layers of
//! the policies (e.g. 16 rows for an 8-D action's means and log-stds), on AVX-512.
//!
//! Why by hand: the gemm crate packs the right operand into panels before every product,
//! which for so few rows costs about as many instructions as the arithmetic, and its kernel
//! for one register of rows keeps too few sums in flight to hide the FMA latency. Here each
//! output column is one register of rows, eight columns are summed at once (eight FMA
//! chains, enough for two FMA units of four cycles' latency), and the right operand is read
//! where it lies, one broadcast element per FMA. Measured on a Zen 5 AMD EPYC, one thread
//! (`cargo bench -p nets --bench gemm`): 16 x 256 x 256 at about 1.5x the gemm crate's rate,
//! 8 and 4 rows at 1.5-1.6x. With one row the lanes would be 15/16 idle; the gemm crate's
//! own path for it stays.
//!
//! Every output element is summed over k in order with one FMA per term, as the gemm crate's
//! kernel does when k fits one of its blocks, so the two give the same values there (the
//! test `narrow_products_match_the_gemm_crate_and_nalgebra`): switching kernels changes no
//! result.

/// Fewest and most output rows this kernel takes.
pub(super) const ROWS: std::ops::RangeInclusive<usize> = 4..=16;

/// Whether this CPU runs the kernel (AVX-512 F, with the crate's `avx512` feature).
pub(super) fn available() -> bool {
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    {
        static AVAILABLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *AVAILABLE.get_or_init(|| std::arch::is_x86_feature_detected!("avx512f"))
    }
    #[cfg(not(all(target_arch = "x86_64", feature = "avx512")))]
    false
}

/// The right operand's element (p, j) lies at `p * row_stride + j * col_stride`.
#[derive(Clone, Copy)]
pub(super) struct Strided<'a> {
    pub data: &'a [f32],
    pub row_stride: usize,
    pub col_stride: usize,
}

/// `c = alpha * a * b + beta * c` for a column-major `m x k` matrix `a` (leading dimension
/// m), `b` of `k x n` and an `m x n` block `c` with leading dimension `ldc`; `c` is not read
/// when `beta` is 0. Panics unless [`available`], `m` is in [`ROWS`] and the slices hold
/// every element the shapes name.
#[allow(clippy::too_many_arguments)]
pub(super) fn gemm(
    alpha: f32,
    a: &[f32],
    b: Strided,
    beta: f32,
    c: &mut [f32],
    m: usize,
    n: usize,
    k: usize,
    ldc: usize,
) {
    assert!(available() && ROWS.contains(&m), "narrow kernel: {m} rows");
    assert!(a.len() >= m * k, "narrow kernel: left operand too small");
    if n == 0 {
        return;
    }
    assert!(
        c.len() >= (n - 1) * ldc + m,
        "narrow kernel: output too small"
    );
    if k > 0 {
        let last = (k - 1) * b.row_stride + (n - 1) * b.col_stride;
        assert!(
            b.data.len() > last,
            "narrow kernel: right operand too small"
        );
    }
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    // SAFETY: AVX-512 F is present (`available`), and the asserts above bound every index
    // the kernel reads or writes.
    unsafe {
        avx512::gemm(alpha, a, b, beta, c, m, n, k, ldc)
    }
    // Without AVX-512 `available` is false and the first assert stopped the call.
    #[cfg(not(all(target_arch = "x86_64", feature = "avx512")))]
    let _ = (alpha, beta);
}

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
mod avx512 {
    use super::Strided;
    use std::arch::x86_64::*;

    /// Output columns summed at once.
    const COLS: usize = 8;

    /// # Safety
    /// AVX-512 F must be present and the slices as [`super::gemm`] checks them.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemm(
        alpha: f32,
        a: &[f32],
        b: Strided,
        beta: f32,
        c: &mut [f32],
        m: usize,
        n: usize,
        k: usize,
        ldc: usize,
    ) {
        let rows: __mmask16 = (((1u32 << m) - 1) & 0xffff) as u16;
        let (a, c) = (a.as_ptr(), c.as_mut_ptr());
        let (rs, cs) = (b.row_stride, b.col_stride);
        let b = b.data.as_ptr();
        // SAFETY (all blocks below): `a` holds m x k, `b` every (p, j) with p < k and j < n,
        // `c` every (i, j) with i < m and j < n at i + j * ldc (checked by the caller); the
        // masked loads and stores touch rows below m only.
        let store = |sum: __m512, j: usize| unsafe {
            let dst = c.add(j * ldc);
            let mut v = if alpha == 1.0 {
                sum
            } else {
                _mm512_mul_ps(sum, _mm512_set1_ps(alpha))
            };
            if beta != 0.0 {
                let old = _mm512_maskz_loadu_ps(rows, dst);
                v = _mm512_fmadd_ps(_mm512_set1_ps(beta), old, v);
            }
            _mm512_mask_storeu_ps(dst, rows, v);
        };
        let mut j = 0;
        while j + COLS <= n {
            let mut sums = [_mm512_setzero_ps(); COLS];
            for p in 0..k {
                let w = unsafe { _mm512_maskz_loadu_ps(rows, a.add(p * m)) };
                for (q, sum) in sums.iter_mut().enumerate() {
                    let x = unsafe { *b.add(p * rs + (j + q) * cs) };
                    *sum = _mm512_fmadd_ps(w, _mm512_set1_ps(x), *sum);
                }
            }
            for (q, &sum) in sums.iter().enumerate() {
                store(sum, j + q);
            }
            j += COLS;
        }
        for j in j..n {
            let mut sum = _mm512_setzero_ps();
            for p in 0..k {
                let w = unsafe { _mm512_maskz_loadu_ps(rows, a.add(p * m)) };
                let x = unsafe { *b.add(p * rs + j * cs) };
                sum = _mm512_fmadd_ps(w, _mm512_set1_ps(x), sum);
            }
            store(sum, j);
        }
    }
}
