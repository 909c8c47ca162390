//! Hidden layers' forward products with their bias and ReLU in the same pass,
//! `y = relu(w x + bias)`, on AVX-512: the bulk of every network's forward work.
//!
//! Why by hand: the gemm crate cannot apply an epilogue, so its product was followed by a
//! separate bias-and-ReLU pass over the output (about 2% of a RIS update), and it packs
//! both operands before each product. Here each tile of 32 output rows by 12 columns is
//! summed in 24 registers, the left operand's columns read where they lie (32 rows of a
//! column-major weight matrix are contiguous) and the right operand's elements broadcast,
//! and the bias and ReLU are applied to the sums before the one store.
//!
//! Every output element is summed over k in order from zero with one FMA per term, as the
//! gemm crate's kernel does when k fits one of its blocks, and the bias and ReLU are the
//! operations of `kernels::add_bias_relu`: the same values as the product followed by that
//! pass (the test `fused_layers_match_the_gemm_crate_then_bias_and_relu`).

/// Whether this CPU runs the kernel (AVX-512 F, with the crate's `avx512` feature) for `m`
/// output rows (a multiple of 16).
pub(super) fn available(m: usize) -> bool {
    m > 0 && m.is_multiple_of(16) && super::narrow::available()
}

/// `y = relu(w x + bias)` for a column-major `m x k` matrix `w` (leading dimension m), `x`
/// of `k x n` (leading dimension k) and `y` of `m x n` (leading dimension m). Panics unless
/// [`available`] and the slices hold every element the shapes name.
pub(super) fn relu_layer(
    w: &[f32],
    x: &[f32],
    bias: &[f32],
    y: &mut [f32],
    (m, n, k): (usize, usize, usize),
) {
    assert!(available(m), "fused layer kernel: {m} rows");
    assert!(
        w.len() >= m * k && x.len() >= k * n && bias.len() >= m && y.len() >= m * n,
        "fused layer kernel: an operand is smaller than its shape"
    );
    #[cfg(all(target_arch = "x86_64", feature = "avx512"))]
    // SAFETY: AVX-512 F is present (`available`), and the asserts above bound every index
    // the kernel reads or writes.
    unsafe {
        avx512::relu_layer(w, x, bias, y, m, n, k)
    }
    // Without AVX-512 `available` is false and the first assert stopped the call.
    #[cfg(not(all(target_arch = "x86_64", feature = "avx512")))]
    let _ = (w, x, bias, y, n, k);
}

#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
mod avx512 {
    use std::arch::x86_64::*;

    /// Output columns of a tile.
    const COLS: usize = 12;

    /// # Safety
    /// AVX-512 F must be present and the slices as [`super::relu_layer`] checks them.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn relu_layer(
        w: &[f32],
        x: &[f32],
        bias: &[f32],
        y: &mut [f32],
        m: usize,
        n: usize,
        k: usize,
    ) {
        let p = Pointers {
            w: w.as_ptr(),
            x: x.as_ptr(),
            bias: bias.as_ptr(),
            y: y.as_mut_ptr(),
            m,
            k,
        };
        // Row tiles of 32 (a last one of 16), each over every column tile: the tile's 32 x k
        // weights (32 KiB at k = 256) stay in L1 while the columns stream past.
        let mut r = 0;
        while r < m {
            let two = r + 32 <= m;
            let mut j = 0;
            while j < n {
                let cols = COLS.min(n - j);
                // SAFETY: rows r..r + 16 (or 32) < m and columns j..j + cols <= n.
                unsafe {
                    match (two, cols) {
                        (true, 12) => tile::<2, 12>(p, r, j),
                        (true, c) => tail::<2>(p, r, j, c),
                        (false, 12) => tile::<1, 12>(p, r, j),
                        (false, c) => tail::<1>(p, r, j, c),
                    }
                }
                j += cols;
            }
            r += if two { 32 } else { 16 };
        }
    }

    /// The operands as raw pointers with the two leading dimensions.
    #[derive(Clone, Copy)]
    struct Pointers {
        w: *const f32,
        x: *const f32,
        bias: *const f32,
        y: *mut f32,
        m: usize,
        k: usize,
    }

    /// A tile of fewer than [`COLS`] columns.
    ///
    /// # Safety
    /// As [`tile`].
    #[target_feature(enable = "avx512f")]
    unsafe fn tail<const R: usize>(p: Pointers, r: usize, j: usize, cols: usize) {
        // SAFETY: as the caller's.
        unsafe {
            match cols {
                1 => tile::<R, 1>(p, r, j),
                2 => tile::<R, 2>(p, r, j),
                3 => tile::<R, 3>(p, r, j),
                4 => tile::<R, 4>(p, r, j),
                5 => tile::<R, 5>(p, r, j),
                6 => tile::<R, 6>(p, r, j),
                7 => tile::<R, 7>(p, r, j),
                8 => tile::<R, 8>(p, r, j),
                9 => tile::<R, 9>(p, r, j),
                10 => tile::<R, 10>(p, r, j),
                _ => tile::<R, 11>(p, r, j),
            }
        }
    }

    /// Rows `r..r + 16 R`, columns `j..j + C` of the output: C x R sums over k, then the
    /// bias, ReLU and one store each.
    ///
    /// # Safety
    /// AVX-512 F; rows `r + 16 R <= m`, columns `j + C <= n` of operands as checked by
    /// [`super::relu_layer`].
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile<const R: usize, const C: usize>(p: Pointers, r: usize, j: usize) {
        let mut sums = [[_mm512_setzero_ps(); R]; C];
        // SAFETY (the loads and stores below): w holds m x k, x holds k x n and y m x n
        // column-major, bias m values; the tile's rows and columns are inside them.
        unsafe {
            let x = p.x.add(j * p.k);
            for q in 0..p.k {
                let col = p.w.add(q * p.m + r);
                let mut wq = [_mm512_setzero_ps(); R];
                for (i, v) in wq.iter_mut().enumerate() {
                    *v = _mm512_loadu_ps(col.add(16 * i));
                }
                for (c, sum) in sums.iter_mut().enumerate() {
                    let b = _mm512_set1_ps(*x.add(c * p.k + q));
                    for (s, &v) in sum.iter_mut().zip(&wq) {
                        *s = _mm512_fmadd_ps(v, b, *s);
                    }
                }
            }
            let zero = _mm512_setzero_ps();
            for (c, sum) in sums.iter().enumerate() {
                let out = p.y.add((j + c) * p.m + r);
                for (i, &s) in sum.iter().enumerate() {
                    let b = _mm512_loadu_ps(p.bias.add(r + 16 * i));
                    _mm512_storeu_ps(out.add(16 * i), _mm512_max_ps(_mm512_add_ps(s, b), zero));
                }
            }
        }
    }
}
