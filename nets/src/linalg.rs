//! The one GEMM entry point of the crate, on column-major slices with arbitrary strides (so
//! transposes cost nothing). By default it calls the `gemm` crate's AVX-512 kernels: measured
//! on this project's machine they run the networks' products 1.3-1.7x faster than
//! `matrixmultiply` (the crate nalgebra uses), and batch-1 inference ~8x faster (`cargo bench
//! -p nets --bench gemm`). Products of 4 to 16 output rows (the policies' output layers) run
//! on this crate's own AVX-512 kernel instead ([`narrow`]), 1.5x the gemm crate's rate there,
//! and hidden layers with their bias and ReLU on another ([`relu_layer`], [`dense`]).
//!
//! Optionally a process hands its products to Intel MKL's `cblas_sgemm` instead ([`use_mkl`],
//! or [`use_mkl_from_env`] with `GCRL_MKL_LIB`; `deploy/install-mkl.sh` fetches the library
//! from PyPI). MKL is the library PyTorch's CPU build runs its products on; measured here in
//! the RIS update at batch 256 (one thread, same minutes) it ran the 256 x 256 x 256 products
//! at ~118 GFLOP/s against the crate's ~105 and the 16-row output layers at ~80 against ~58.
//! It is loaded at run time (`dlopen`), not linked, so that the default build, the tests and
//! CI need nothing outside crates.io; MKL runs in its sequential layer (the network code
//! splits work over its own threads, `crate::parallel`).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod dense;
mod narrow;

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

/// Errors of selecting the MKL backend.
#[derive(Debug, thiserror::Error)]
pub enum BlasError {
    /// The loader's message names the file (dlopen's `PATH: reason`).
    #[error("loading MKL: {cause} (run deploy/install-mkl.sh, or unset GCRL_MKL_LIB)")]
    Load { cause: libloading::Error },
    #[error("{path} has no symbol `{symbol}`: not Intel MKL's runtime library (libmkl_rt)")]
    Symbol { path: PathBuf, symbol: &'static str },
    #[error("MKL from {path} could not switch to its sequential threading layer")]
    ThreadingLayer { path: PathBuf },
    #[error("MKL from {path} refused its strict reproducible mode (MKL_CBWR_Set returned {code})")]
    Reproducibility { path: PathBuf, code: i32 },
    #[error("MKL from {path} computed a wrong test product ({got:?}, expected {expected:?}): an ILP64 build or a different interface layer?")]
    WrongProduct {
        path: PathBuf,
        got: [f32; 4],
        expected: [f32; 4],
    },
}

/// `cblas_sgemm(layout, trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc)` of the
/// LP64 interface.
type CblasSgemm = unsafe extern "C" fn(
    i32,
    i32,
    i32,
    i32,
    i32,
    i32,
    f32,
    *const f32,
    i32,
    *const f32,
    i32,
    f32,
    *mut f32,
    i32,
);

const CBLAS_COL_MAJOR: i32 = 102;
const CBLAS_NO_TRANS: i32 = 111;
const CBLAS_TRANS: i32 = 112;
const MKL_THREADING_SEQUENTIAL: i32 = 1;
/// Strict conditional numerical reproducibility on the CPU's own code branch: the same bits
/// from run to run whatever the arrays' alignment (without it MKL's results may depend on
/// where the allocator put a buffer, which would break lockstep's bit-for-bit resume).
/// Measured here: no cost in the RIS update (0.97x, 8 alternated rounds, noise).
const MKL_CBWR_AUTO: i32 = 2;
const MKL_CBWR_STRICT: i32 = 0x10000;
const MKL_CBWR_SUCCESS: i32 = 0;

/// MKL's `cblas_sgemm` once [`use_mkl`] succeeded; every product goes through it from then on.
static MKL_SGEMM: OnceLock<CblasSgemm> = OnceLock::new();

/// The library running the products now: `"mkl"` or `"gemm crate"`.
pub fn backend() -> &'static str {
    if MKL_SGEMM.get().is_some() {
        "mkl"
    } else {
        "gemm crate"
    }
}

/// The instruction set the `gemm` crate's products and the elementwise kernels
/// (`crate::kernels`) run on in this process: `"AVX-512"` where the CPU has it and the
/// crate's `avx512` feature is on, else `"AVX2+FMA"` where the CPU has those, else
/// `"generic"` (MKL, when in use, picks its own).
pub fn kernel_isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        #[cfg(feature = "avx512")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "AVX-512";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "AVX2+FMA";
        }
    }
    "generic"
}

/// Runs every product of the process on MKL's `cblas_sgemm` from `path` (`libmkl_rt.so.2`),
/// in its sequential layer and strict reproducible mode, after checking one small product
/// against the `gemm` crate. Call it before the first product (workspaces do not care;
/// results differ in the last bits from the default backend). A second call once MKL is in
/// use does nothing.
pub fn use_mkl(path: &Path) -> Result<(), BlasError> {
    if MKL_SGEMM.get().is_some() {
        return Ok(());
    }
    let p = || path.to_path_buf();
    // SAFETY: loading runs the library's initialisers; MKL's are sound to run at any time.
    // The library is leaked, so the function pointers taken from it stay valid for the
    // rest of the process, and they are called with the C signatures MKL documents.
    let sgemm = unsafe {
        let lib = libloading::Library::new(path).map_err(|cause| BlasError::Load { cause })?;
        let lib: &'static libloading::Library = Box::leak(Box::new(lib));
        let symbol = |symbol: &'static str| {
            move |_: libloading::Error| BlasError::Symbol { path: p(), symbol }
        };
        let set_layer = *lib
            .get::<unsafe extern "C" fn(i32) -> i32>(b"MKL_Set_Threading_Layer\0")
            .map_err(symbol("MKL_Set_Threading_Layer"))?;
        if set_layer(MKL_THREADING_SEQUENTIAL) != MKL_THREADING_SEQUENTIAL {
            return Err(BlasError::ThreadingLayer { path: p() });
        }
        let cbwr_set = *lib
            .get::<unsafe extern "C" fn(i32) -> i32>(b"MKL_CBWR_Set\0")
            .map_err(symbol("MKL_CBWR_Set"))?;
        let code = cbwr_set(MKL_CBWR_AUTO | MKL_CBWR_STRICT);
        if code != MKL_CBWR_SUCCESS {
            return Err(BlasError::Reproducibility { path: p(), code });
        }
        *lib.get::<CblasSgemm>(b"cblas_sgemm\0")
            .map_err(symbol("cblas_sgemm"))?
    };
    // [1 3; 2 4] * [5 7; 6 8], column-major, by MKL and by the crate.
    let (a, b) = ([1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]);
    let (mut got, mut expected) = ([0.0f32; 4], [0.0f32; 4]);
    let product = Product::new(
        1.0,
        Operand::new(&a, 2, 2),
        Operand::new(&b, 2, 2),
        0.0,
        2,
        2,
        2,
    );
    // SAFETY: `sgemm` is the library's `cblas_sgemm` symbol.
    unsafe { product.on_mkl(sgemm, &mut got) };
    product.on_gemm_crate(&mut expected);
    if got != expected {
        return Err(BlasError::WrongProduct {
            path: p(),
            got,
            expected,
        });
    }
    let _ = MKL_SGEMM.set(sgemm);
    Ok(())
}

/// [`use_mkl`] with the path in the environment variable `GCRL_MKL_LIB`, when it is set and
/// not empty; returns the path used (`None`: the `gemm` crate stays).
pub fn use_mkl_from_env() -> Result<Option<PathBuf>, BlasError> {
    match std::env::var_os("GCRL_MKL_LIB") {
        Some(path) if !path.is_empty() => {
            let path = PathBuf::from(path);
            use_mkl(&path)?;
            Ok(Some(path))
        }
        _ => Ok(None),
    }
}

/// `c = alpha * a * b + beta * c` with `c` a column-major `m x n` matrix.
pub fn gemm(alpha: f32, a: Operand, b: Operand, beta: f32, c: &mut [f32], m: usize, n: usize) {
    gemm_strided(alpha, a, b, beta, c, m, n, m)
}

/// `y = relu(w x + bias)`, a hidden layer's forward pass, for column-major `w` (`m x k`), `x`
/// (`k x n`) and `y` (`m x n`, overwritten): on this crate's kernel that adds the bias and
/// applies the ReLU before its one store ([`dense`], AVX-512 with `m` a multiple of 16), else
/// as [`gemm`] followed by [`crate::kernels::add_bias_relu`] (the same values).
pub fn relu_layer(w: &[f32], x: &[f32], bias: &[f32], y: &mut [f32], m: usize, n: usize, k: usize) {
    if n == 0 {
        return;
    }
    if MKL_SGEMM.get().is_none() && dense::available(m) {
        #[cfg(feature = "count-flops")]
        flop_count::add(2 * m * n * k);
        dense::relu_layer(w, x, bias, y, (m, n, k));
    } else {
        let y = &mut y[..m * n];
        gemm(
            1.0,
            Operand::new(w, m, k),
            Operand::new(x, k, n),
            0.0,
            y,
            m,
            n,
        );
        crate::kernels::add_bias_relu(y, &bias[..m]);
    }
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
    let product = Product::new(alpha, a, b, beta, m, n, ldc);
    #[cfg(feature = "count-flops")]
    flop_count::add(2 * m * n * product.k);
    match MKL_SGEMM.get() {
        // SAFETY: the pointer was taken from MKL's `cblas_sgemm` by `use_mkl`.
        Some(&sgemm) => unsafe { product.on_mkl(sgemm, c) },
        None if product.is_narrow() => product.on_narrow(c),
        None => product.on_gemm_crate(c),
    }
}

/// With the `count-flops` feature (for tests): the FLOPs of every product through
/// [`gemm_strided`], 2 m n k each, summed over all threads of the process. The learner's
/// tests check its algorithms' FLOP formulas (`update_flops`) against it.
#[cfg(feature = "count-flops")]
pub mod flop_count {
    use std::sync::atomic::{AtomicU64, Ordering};

    static FLOPS: AtomicU64 = AtomicU64::new(0);

    pub(super) fn add(flops: usize) {
        FLOPS.fetch_add(flops as u64, Ordering::Relaxed);
    }

    /// The FLOPs counted since the last call, and a restart of the count.
    pub fn take() -> u64 {
        FLOPS.swap(0, Ordering::Relaxed)
    }
}

/// One product `c = alpha * a * b + beta * c` into an `m x n` block with leading dimension
/// `ldc`, its shapes checked.
struct Product<'a> {
    alpha: f32,
    a: Operand<'a>,
    b: Operand<'a>,
    beta: f32,
    m: usize,
    n: usize,
    k: usize,
    ldc: usize,
}

impl<'a> Product<'a> {
    fn new(
        alpha: f32,
        a: Operand<'a>,
        b: Operand<'a>,
        beta: f32,
        m: usize,
        n: usize,
        ldc: usize,
    ) -> Self {
        let (am, ak) = a.shape();
        let (bk, bn) = b.shape();
        assert!(
            am == m && bn == n && ak == bk,
            "gemm shapes ({am}x{ak})*({bk}x{bn}) -> {m}x{n}"
        );
        assert!(ldc >= m, "gemm output stride below its row count");
        Self {
            alpha,
            a,
            b,
            beta,
            m,
            n,
            k: ak,
            ldc,
        }
    }

    /// Panics unless `c` holds the whole output block.
    fn check_output(&self, c: &[f32]) {
        assert!(
            self.n == 0 || c.len() >= (self.n - 1) * self.ldc + self.m,
            "gemm output too small"
        );
    }

    /// # Safety
    /// `sgemm` must be MKL's LP64 `cblas_sgemm`.
    unsafe fn on_mkl(&self, sgemm: CblasSgemm, c: &mut [f32]) {
        self.check_output(c);
        let int = |v: usize| i32::try_from(v).expect("gemm dimension beyond i32");
        let trans = |o: &Operand| {
            if o.transposed {
                CBLAS_TRANS
            } else {
                CBLAS_NO_TRANS
            }
        };
        // A column-major operand of `rows` rows has leading dimension `rows` (BLAS wants
        // >= 1); `Operand::new` and `new` bound every element the product reads or writes.
        sgemm(
            CBLAS_COL_MAJOR,
            trans(&self.a),
            trans(&self.b),
            int(self.m),
            int(self.n),
            int(self.k),
            self.alpha,
            self.a.data.as_ptr(),
            int(self.a.rows.max(1)),
            self.b.data.as_ptr(),
            int(self.b.rows.max(1)),
            self.beta,
            c.as_mut_ptr(),
            int(self.ldc.max(1)),
        )
    }

    /// Whether [`narrow`]'s kernel takes the product.
    fn is_narrow(&self) -> bool {
        !self.a.transposed && narrow::ROWS.contains(&self.m) && narrow::available()
    }

    fn on_narrow(&self, c: &mut [f32]) {
        self.check_output(c);
        let (row_stride, col_stride) = self.b.strides();
        let b = narrow::Strided {
            data: self.b.data,
            row_stride: row_stride as usize,
            col_stride: col_stride as usize,
        };
        let (alpha, beta) = (self.alpha, self.beta);
        narrow::gemm(
            alpha,
            self.a.data,
            b,
            beta,
            c,
            self.m,
            self.n,
            self.k,
            self.ldc,
        );
    }

    fn on_gemm_crate(&self, c: &mut [f32]) {
        self.check_output(c);
        let (rsa, csa) = self.a.strides();
        let (rsb, csb) = self.b.strides();
        // SAFETY: `Operand::new`, `new` and `check_output` guarantee that every index the
        // kernel touches, i*rs + j*cs for i < rows and j < cols, lies inside the three
        // slices, and `c` does not alias `a` or `b` (it is borrowed mutably).
        // Note the crate's convention: dst = alpha_dst * dst + beta_prod * lhs * rhs.
        unsafe {
            gemm::gemm(
                self.m,
                self.n,
                self.k,
                c.as_mut_ptr(),
                self.ldc as isize,
                1,
                self.beta != 0.0,
                self.a.data.as_ptr(),
                csa,
                rsa,
                self.b.data.as_ptr(),
                csb,
                rsb,
                self.beta,
                self.alpha,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn a_missing_or_foreign_mkl_library_is_a_clear_error() {
        let err = use_mkl(Path::new("/nonexistent/libmkl_rt.so.2")).unwrap_err();
        assert!(matches!(err, BlasError::Load { .. }), "{err}");
        assert_eq!(
            err.to_string()
                .matches("/nonexistent/libmkl_rt.so.2")
                .count(),
            1,
            "{err}"
        );
        // A real shared library without MKL's symbols (glibc's maths library).
        let libm = [
            "/lib/x86_64-linux-gnu/libm.so.6",
            "/usr/lib64/libm.so.6",
            "/usr/lib/libm.so.6",
        ]
        .into_iter()
        .map(Path::new)
        .find(|p| p.exists())
        .expect("libm on this system");
        let err = use_mkl(libm).unwrap_err();
        assert!(
            matches!(
                err,
                BlasError::Symbol {
                    symbol: "MKL_Set_Threading_Layer",
                    ..
                }
            ),
            "{err}"
        );
        assert_eq!(
            err.to_string().matches("MKL_Set_Threading_Layer").count(),
            1
        );
        assert_eq!(backend(), "gemm crate");
    }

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

    /// Every shape around the narrow kernel's (1 to 17 rows; column counts around its block
    /// of 8; k from 0), both layouts of the right operand, output blocks inside taller
    /// matrices, and alpha / beta: through `gemm_strided` (the narrow kernel where it
    /// applies) against nalgebra, and to the same values as the gemm crate with alpha = 1
    /// (but for the crate's matrix-vector path, one column with beta != 0, which sums in
    /// another order). With beta = 0 the output's old values (NaN here) must not be read.
    /// The fused hidden-layer kernel gives the values of the gemm crate's product followed by
    /// `kernels::add_bias_relu`, bit for bit, over row counts with one and two register tiles
    /// and every column tail; row counts it does not take fall back.
    #[test]
    fn fused_layers_match_the_gemm_crate_then_bias_and_relu() {
        let value = |i: usize| ((i * 7919 % 23) as f32 - 11.0) * 0.037;
        let mut fused_cases = 0;
        for &m in &[16, 32, 48, 256, 20] {
            for n in (1..=26).chain([255, 256]) {
                for &k in &[0, 1, 7, 62, 256, 300] {
                    let w = DMatrix::<f32>::from_fn(m, k, |i, j| value(i + 31 * j));
                    let x = DMatrix::<f32>::from_fn(k, n, |i, j| value(5 + i * 3 + j));
                    let bias: Vec<f32> = (0..m).map(|i| value(i * 11 + 2)).collect();
                    let mut y = vec![f32::NAN; m * n];
                    relu_layer(w.as_slice(), x.as_slice(), &bias, &mut y, m, n, k);
                    fused_cases += usize::from(dense::available(m));
                    let mut reference = vec![f32::NAN; m * n];
                    let (wo, xo) = (
                        Operand::new(w.as_slice(), m, k),
                        Operand::new(x.as_slice(), k, n),
                    );
                    Product::new(1.0, wo, xo, 0.0, m, n, m).on_gemm_crate(&mut reference);
                    crate::kernels::add_bias_relu(&mut reference, &bias);
                    let wx = &w * &x;
                    for (at, (&got, &want)) in y.iter().zip(&reference).enumerate() {
                        let (i, j) = (at % m, at / m);
                        let case = format!("{m}x{k}x{n} ({i}, {j})");
                        let exact = (wx[(i, j)] + bias[i]).max(0.0);
                        assert!((got - exact).abs() < 1e-4, "{case}: {got} vs {exact}");
                        assert_eq!(got.to_bits(), want.to_bits(), "{case}");
                    }
                }
            }
        }
        if dense::available(16) {
            assert_eq!(
                fused_cases,
                4 * 28 * 6,
                "every row count but 20 on the fused kernel"
            );
        }
    }

    #[test]
    fn narrow_products_match_the_gemm_crate_and_nalgebra() {
        let value = |i: usize| ((i * 7919 % 23) as f32 - 11.0) * 0.037;
        let mut narrow_cases = 0;
        for m in 1..=17 {
            for &n in &[1, 7, 8, 9, 17] {
                for &k in &[0, 1, 5, 70, 256] {
                    for transposed_b in [false, true] {
                        for &(alpha, beta) in &[(1.0, 0.0), (1.0, 1.0), (-0.5, 0.5)] {
                            let a = DMatrix::<f32>::from_fn(m, k, |i, j| value(i + 31 * j));
                            let b = DMatrix::<f32>::from_fn(k, n, |i, j| value(5 + i * 3 + j));
                            let bt = b.transpose();
                            let bo = if transposed_b {
                                Operand::new(bt.as_slice(), n, k).t()
                            } else {
                                Operand::new(b.as_slice(), k, n)
                            };
                            let ldc = m + 3;
                            let old = |i: usize| if beta == 0.0 { f32::NAN } else { value(i) };
                            let c0: Vec<f32> = (0..ldc * n).map(old).collect();
                            let mut c = c0.clone();
                            let ao = Operand::new(a.as_slice(), m, k);
                            gemm_strided(alpha, ao, bo, beta, &mut c, m, n, ldc);
                            let product = Product::new(alpha, ao, bo, beta, m, n, ldc);
                            narrow_cases += usize::from(product.is_narrow());
                            let mut reference = c0.clone();
                            product.on_gemm_crate(&mut reference);
                            let ab = &a * &b;
                            for j in 0..n {
                                for i in 0..m {
                                    let at = i + j * ldc;
                                    let old = if beta == 0.0 { 0.0 } else { beta * c0[at] };
                                    let want = alpha * ab[(i, j)] + old;
                                    let case = format!("{m}x{k}x{n} bt {transposed_b} alpha {alpha} beta {beta} ({i}, {j})");
                                    assert!(
                                        (c[at] - want).abs() < 1e-4,
                                        "{case}: {} vs {want}",
                                        c[at]
                                    );
                                    if alpha == 1.0 && (beta == 0.0 || n > 1) {
                                        // Equal values (0 and -0 alike).
                                        assert_eq!(c[at], reference[at], "{case}");
                                    }
                                }
                                // Rows below the block are left alone.
                                for i in m..ldc.min(c.len() - j * ldc) {
                                    let at = i + j * ldc;
                                    assert!(
                                        c[at].to_bits() == c0[at].to_bits(),
                                        "row {i} of column {j} written"
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
        if narrow::available() {
            assert_eq!(
                narrow_cases,
                13 * 5 * 5 * 2 * 3,
                "cases on the narrow kernel"
            );
        }
    }
}
