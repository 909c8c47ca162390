//! The one GEMM entry point of the crate, on column-major slices with arbitrary strides (so
//! transposes cost nothing). It calls the `gemm` crate's AVX-512 kernels: measured on this
//! project's machine they run the networks' products 1.3-1.7x faster than `matrixmultiply`
//! (the crate nalgebra uses), and batch-1 inference ~8x faster (`cargo bench -p nets --bench gemm`).

/// A column-major `rows x cols` operand, optionally read transposed.
#[derive(Clone, Copy)]
pub struct Operand<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub transposed: bool,
}

impl<'a> Operand<'a> {
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert!(data.len() >= rows * cols, "operand smaller than its shape");
        Self {
            data,
            rows,
            cols,
            transposed: false,
        }
    }

    pub fn t(self) -> Self {
        Self {
            transposed: !self.transposed,
            ..self
        }
    }

    /// Shape as used in the product.
    fn shape(&self) -> (usize, usize) {
        if self.transposed {
            (self.cols, self.rows)
        } else {
            (self.rows, self.cols)
        }
    }

    /// (row stride, column stride) of the operand as used in the product.
    fn strides(&self) -> (isize, isize) {
        if self.transposed {
            (self.rows as isize, 1)
        } else {
            (1, self.rows as isize)
        }
    }
}

/// `c = alpha * a * b + beta * c` with `c` a column-major `m x n` matrix.
pub fn gemm(alpha: f32, a: Operand, b: Operand, beta: f32, c: &mut [f32], m: usize, n: usize) {
    gemm_strided(alpha, a, b, beta, c, m, n, m)
}

/// [`gemm`] into an `m x n` block of a column-major matrix with `ldc` rows (`ldc >= m`),
/// e.g. some rows of a taller matrix: column j of the block starts at `c[j * ldc]`.
#[allow(clippy::too_many_arguments)]
pub fn gemm_strided(
    alpha: f32,
    a: Operand,
    b: Operand,
    beta: f32,
    c: &mut [f32],
    m: usize,
    n: usize,
    ldc: usize,
) {
    let (am, ak) = a.shape();
    let (bk, bn) = b.shape();
    assert!(
        am == m && bn == n && ak == bk,
        "gemm shapes ({am}x{ak})*({bk}x{bn}) -> {m}x{n}"
    );
    assert!(ldc >= m, "gemm output stride below its row count");
    assert!(
        n == 0 || c.len() >= (n - 1) * ldc + m,
        "gemm output too small"
    );
    let (rsa, csa) = a.strides();
    let (rsb, csb) = b.strides();
    // SAFETY: the asserts above guarantee that every index the kernel touches,
    // i*rs + j*cs for i < rows and j < cols, lies inside the three slices, and `c` does not
    // alias `a` or `b` (it is borrowed mutably).
    // Note the crate's convention: dst = alpha_dst * dst + beta_prod * lhs * rhs.
    unsafe {
        gemm::gemm(
            m,
            n,
            ak,
            c.as_mut_ptr(),
            ldc as isize,
            1,
            beta != 0.0,
            a.data.as_ptr(),
            csa,
            rsa,
            b.data.as_ptr(),
            csb,
            rsb,
            beta,
            alpha,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn matches_nalgebra_for_every_transpose_combination() {
        let a = DMatrix::<f32>::from_fn(3, 4, |i, j| (i * 4 + j) as f32 * 0.1 - 0.5);
        let b = DMatrix::<f32>::from_fn(4, 2, |i, j| (i + 2 * j) as f32 * 0.3 - 1.0);
        let expected = &a * &b;
        let at = a.transpose();
        let bt = b.transpose();
        for (ao, bo) in [
            (
                Operand::new(a.as_slice(), 3, 4),
                Operand::new(b.as_slice(), 4, 2),
            ),
            (
                Operand::new(at.as_slice(), 4, 3).t(),
                Operand::new(b.as_slice(), 4, 2),
            ),
            (
                Operand::new(a.as_slice(), 3, 4),
                Operand::new(bt.as_slice(), 2, 4).t(),
            ),
            (
                Operand::new(at.as_slice(), 4, 3).t(),
                Operand::new(bt.as_slice(), 2, 4).t(),
            ),
        ] {
            let mut c = vec![1.0; 6];
            gemm(1.0, ao, bo, 0.0, &mut c, 3, 2);
            let got = DMatrix::from_column_slice(3, 2, &c);
            assert!((got - &expected).abs().max() < 1e-5);
        }
        // beta accumulates.
        let mut c = expected.as_slice().to_vec();
        gemm(
            1.0,
            Operand::new(a.as_slice(), 3, 4),
            Operand::new(b.as_slice(), 4, 2),
            1.0,
            &mut c,
            3,
            2,
        );
        let got = DMatrix::from_column_slice(3, 2, &c);
        assert!((got - 2.0 * &expected).abs().max() < 1e-5);
    }
}
