//! The MKL backend against nalgebra's own products, at the networks' shapes. Needs the
//! library: `deploy/install-mkl.sh`, then `GCRL_MKL_LIB=... cargo test --release -p nets
//! --test mkl -- --ignored` (bench/ris_vs_torch.sh runs it before timing with MKL). Its own
//! test binary, because selecting MKL switches every product of the process.

use nalgebra::DMatrix;
use nets::linalg::{self, gemm, gemm_strided, Operand};
use rand::{Rng, SeedableRng};

fn random(rows: usize, cols: usize, rng: &mut impl Rng) -> DMatrix<f32> {
    DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0))
}

#[test]
#[ignore = "needs Intel MKL: set GCRL_MKL_LIB (deploy/install-mkl.sh)"]
fn mkl_products_match_nalgebra_at_the_networks_shapes() {
    let path = linalg::use_mkl_from_env()
        .expect("loading MKL")
        .expect("GCRL_MKL_LIB is not set");
    assert_eq!(linalg::backend(), "mkl", "{}", path.display());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // (m, k, n): hidden layers, 16-row and 1-row output layers, 31/62/70-wide inputs.
    for (m, k, n) in [
        (256, 256, 256),
        (16, 256, 256),
        (1, 256, 256),
        (256, 62, 256),
        (256, 31, 77),
        (3, 4, 2),
    ] {
        let (a, b) = (random(m, k, &mut rng), random(k, n, &mut rng));
        let expected = &a * &b;
        let (at, bt) = (a.transpose(), b.transpose());
        for (ao, bo) in [
            (
                Operand::new(a.as_slice(), m, k),
                Operand::new(b.as_slice(), k, n),
            ),
            (
                Operand::new(at.as_slice(), k, m).t(),
                Operand::new(b.as_slice(), k, n),
            ),
            (
                Operand::new(a.as_slice(), m, k),
                Operand::new(bt.as_slice(), n, k).t(),
            ),
            (
                Operand::new(at.as_slice(), k, m).t(),
                Operand::new(bt.as_slice(), n, k).t(),
            ),
        ] {
            let mut c = vec![f32::NAN; m * n];
            gemm(1.0, ao, bo, 0.0, &mut c, m, n);
            let got = DMatrix::from_column_slice(m, n, &c);
            let err = (got - &expected).abs().max();
            assert!(err < 1e-3, "{m}x{k}x{n}: max error {err}");
        }
        // beta accumulates, and the output may be a block of a taller matrix.
        let ldc = m + 3;
        let mut c = vec![1.0; ldc * n];
        gemm_strided(
            2.0,
            Operand::new(a.as_slice(), m, k),
            Operand::new(b.as_slice(), k, n),
            1.0,
            &mut c,
            m,
            n,
            ldc,
        );
        for j in 0..n {
            for i in 0..ldc {
                let want = if i < m {
                    1.0 + 2.0 * expected[(i, j)]
                } else {
                    1.0
                };
                assert!(
                    (c[j * ldc + i] - want).abs() < 2e-3,
                    "{m}x{k}x{n} at ({i}, {j})"
                );
            }
        }
    }
}
