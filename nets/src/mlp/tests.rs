use super::*;
use crate::gradcheck::{check_in, Tolerance};
use rand::SeedableRng;

pub fn rng() -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(11)
}

pub fn random_matrix(rows: usize, cols: usize, rng: &mut impl Rng) -> DMatrix<f32> {
    DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0))
}

/// Loss = sum(output .* r) in f64, for finite differences.
fn loss(mlp: &Mlp, ws: &mut MlpWorkspace, r: &DMatrix<f32>) -> f64 {
    mlp.forward(ws);
    ws.output()
        .iter()
        .zip(r.iter())
        .map(|(a, b)| (*a as f64) * (*b as f64))
        .sum()
}

#[test]
fn forward_matches_a_naive_implementation() {
    let mut rng = rng();
    let mlp = Mlp::new(&[3, 5, 2], &mut rng);
    let mut ws = mlp.workspace(4);
    let x = random_matrix(3, 4, &mut rng);
    ws.input_mut().copy_from(&x);
    mlp.forward(&mut ws);
    let w0 = DMatrix::from_column_slice(5, 3, &mlp.params[0..15]);
    let b0 = nalgebra::DVector::from_column_slice(&mlp.params[15..20]);
    let w1 = DMatrix::from_column_slice(2, 5, &mlp.params[20..30]);
    let b1 = nalgebra::DVector::from_column_slice(&mlp.params[30..32]);
    let mut h = &w0 * &x;
    for mut c in h.column_iter_mut() {
        c += &b0;
    }
    h.apply(|v| *v = v.max(0.0));
    let mut y = &w1 * &h;
    for mut c in y.column_iter_mut() {
        c += &b1;
    }
    assert!((ws.output() - y).abs().max() < 1e-5);
}

#[test]
fn backward_matches_finite_differences() {
    let mut rng = rng();
    let mut mlp = Mlp::new(&[4, 7, 6, 3], &mut rng);
    let b = 5;
    let mut ws = mlp.workspace(b);
    let x = random_matrix(4, b, &mut rng);
    let r = random_matrix(3, b, &mut rng);
    ws.input_mut().copy_from(&x);
    loss(&mlp, &mut ws, &r);
    let mut grads = vec![0.0; mlp.params.len()];
    mlp.backward(&mut ws, &r, Some(&mut grads), true);
    let input_grad = ws.input_grad().clone();
    let tol = Tolerance {
        abs: 2e-3,
        rel: 1e-2,
    };
    check_in(
        &mut mlp,
        |m| &mut m.params[..],
        &grads,
        1e-3,
        tol,
        |m| loss(m, &mut ws, &r),
    )
    .unwrap_or_else(|m| panic!("param {m}"));
    check_in(
        &mut ws,
        |ws| ws.input_mut().as_mut_slice(),
        input_grad.as_slice(),
        1e-3,
        tol,
        |ws| loss(&mlp, ws, &r),
    )
    .unwrap_or_else(|m| panic!("input {m}"));
    assert_eq!(ws.input(), &x, "the input is restored");
}

#[test]
fn gradients_overwrite_the_buffer_and_can_be_skipped() {
    let mut rng = rng();
    let mlp = Mlp::new(&[2, 3, 1], &mut rng);
    let mut ws = mlp.workspace(2);
    ws.input_mut().copy_from(&random_matrix(2, 2, &mut rng));
    mlp.forward(&mut ws);
    let d = DMatrix::from_element(1, 2, 1.0);
    let mut g1 = vec![0.0; mlp.params.len()];
    mlp.backward(&mut ws, &d, Some(&mut g1), false);
    assert!(g1.iter().any(|&g| g != 0.0));
    // Whatever the buffer held (here NaN), the same gradients come out.
    let mut g2 = vec![f32::NAN; mlp.params.len()];
    mlp.backward(&mut ws, &d, Some(&mut g2), false);
    assert_eq!(g1, g2);
    mlp.backward(&mut ws, &d, None, true);
    assert_eq!(ws.input_grad().shape(), (2, 2));
}

#[test]
fn shards_and_blocks_give_the_single_thread_result() {
    // 700 columns: 3 shards of 234/234/232, each more than one block of BLOCK_COLS.
    let mut rng = rng();
    let mlp = Mlp::new(&[5, 300, 260, 3], &mut rng);
    let b = 700;
    let x = random_matrix(5, b, &mut rng);
    let d = random_matrix(3, b, &mut rng);
    let run = |ws: &mut MlpWorkspace| {
        ws.input_mut().copy_from(&x);
        mlp.forward(ws);
        let mut g = vec![0.5; mlp.params.len()];
        mlp.backward(ws, &d, Some(&mut g), true);
        (ws.output().clone(), ws.input_grad().clone(), g)
    };
    let mut one = mlp.workspace_with_threads(b, 1);
    let mut three = mlp.workspace_with_threads(b, 3);
    assert_eq!((one.shards(), three.shards()), (1, 3));
    let (y1, dx1, g1) = run(&mut one);
    let (y3, dx3, g3) = run(&mut three);
    assert!((&y1 - &y3).abs().max() < 1e-5);
    assert!((&dx1 - &dx3).abs().max() < 1e-5);
    let worst = g1
        .iter()
        .zip(&g3)
        .map(|(a, b)| (a - b).abs() / (1.0 + a.abs()))
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "gradients differ by {worst}");
    // Same thread count, same bits; a second pass on the same workspaces overwrites the
    // gradients (the shards' own buffers hold the last pass's).
    let mut again = mlp.workspace_with_threads(b, 3);
    assert_eq!(run(&mut again).2, g3);
    assert_eq!(run(&mut three).2, g3);
    assert_eq!(run(&mut one).2, g1);
}

#[test]
fn a_restricted_input_gradient_matches_those_rows_of_the_full_one() {
    let mut rng = rng();
    let mlp = Mlp::new(&[7, 20, 3], &mut rng);
    let b = 300;
    let x = random_matrix(7, b, &mut rng);
    let d = random_matrix(3, b, &mut rng);
    let mut full = mlp.workspace_with_threads(b, 2);
    let mut part = mlp.workspace_with_threads(b, 2);
    part.set_input_grad_rows(2..5);
    for ws in [&mut full, &mut part] {
        ws.input_mut().copy_from(&x);
        mlp.forward(ws);
        mlp.backward(ws, &d, None, true);
    }
    let (f, p) = (full.input_grad(), part.input_grad());
    for j in 0..b {
        for r in 2..5 {
            assert!((f[(r, j)] - p[(r, j)]).abs() < 1e-6);
        }
    }
}

#[test]
fn the_input_gradient_of_some_columns_is_the_masked_full_one() {
    // 700 columns over 1 and 3 shards (several blocks each), all input rows and some.
    let mut rng = rng();
    let mlp = Mlp::new(&[7, 300, 260, 2], &mut rng);
    let b = 700;
    let x = random_matrix(7, b, &mut rng);
    let d = random_matrix(2, b, &mut rng);
    let cols: Vec<usize> = (0..b).filter(|j| (j * 7919) % 5 < 2).collect();
    let mut masked = DMatrix::zeros(2, b);
    for &j in &cols {
        masked.set_column(j, &d.column(j));
    }
    for (threads, rows) in [(1, 0..7), (3, 0..7), (1, 2..5), (3, 2..5)] {
        let mut full = mlp.workspace_with_threads(b, threads);
        let mut some = mlp.workspace_with_threads(b, threads);
        for ws in [&mut full, &mut some] {
            ws.set_input_grad_rows(rows.clone());
            ws.input_mut().copy_from(&x);
            mlp.forward(ws);
        }
        mlp.backward(&mut full, &masked, None, true);
        // Stale values from an earlier call must not survive in the other columns.
        mlp.input_grad_of_columns(&mut some, &d, &(0..b).collect::<Vec<_>>());
        mlp.input_grad_of_columns(&mut some, &d, &cols);
        let (f, s) = (full.input_grad(), some.input_grad());
        for j in 0..b {
            for r in rows.clone() {
                let (fv, sv) = (f[(r, j)], s[(r, j)]);
                assert!(
                    (fv - sv).abs() < 1e-6 * (1.0 + fv.abs()),
                    "{threads} threads, row {r}, column {j}: {fv} vs {sv}"
                );
            }
        }
    }
    let mut ws = mlp.workspace_with_threads(b, 1);
    mlp.forward(&mut ws);
    let unsorted = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        mlp.input_grad_of_columns(&mut ws, &d, &[3, 1])
    }));
    assert!(unsorted.is_err(), "unsorted columns are refused");
}

#[test]
fn input_gradient_columns_with_a_lent_scratch_are_those_of_the_whole_pass() {
    // 700 columns, rows 2..5, 420 of the columns cut in two parts run with the scratch of
    // another workspace: each part's columns match the one-pass gradient.
    let mut rng = rng();
    let mlp = Mlp::new(&[7, 300, 260, 2], &mut rng);
    let b = 700;
    let x = random_matrix(7, b, &mut rng);
    let d = random_matrix(2, b, &mut rng);
    let cols: Vec<usize> = (0..b).filter(|j| (j * 7919) % 5 < 3).collect();
    let mut ws = mlp.workspace_with_threads(b, 1);
    ws.set_input_grad_rows(2..5);
    ws.input_mut().copy_from(&x);
    mlp.forward(&mut ws);
    mlp.input_grad_of_columns(&mut ws, &d, &cols);
    let whole = ws.input_grad().clone();
    let mut lender = mlp.workspace_with_threads(b, 1);
    let mut scratch = lender.lend_grad_scratch();
    // The first part spans two blocks of columns.
    for part in [&cols[..300], &cols[300..]] {
        let mut out = vec![f32::NAN; 3 * part.len()];
        mlp.input_grad_columns_into(&ws, &mut scratch, &d, part, &mut out);
        for (k, &j) in part.iter().enumerate() {
            for r in 0..3 {
                let (want, got) = (whole[(2 + r, j)], out[k * 3 + r]);
                assert!(
                    (want - got).abs() < 1e-6 * (1.0 + want.abs()),
                    "row {}, column {j}: {want} vs {got}",
                    2 + r
                );
            }
        }
    }
    lender.restore_grad_scratch(scratch);
    let too_small = GradScratch::default();
    let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut s = too_small;
        mlp.input_grad_columns_into(&ws, &mut s, &d, &cols[..1], &mut [0.0; 3]);
    }));
    assert!(refused.is_err(), "a scratch of another shape is refused");
}

#[test]
fn a_shared_prefix_gives_the_same_output_as_the_full_input() {
    // Columns [p_(c mod 3); x_c] over several blocks and two shards.
    let mut rng = rng();
    let mlp = Mlp::new(&[5, 24, 24, 2], &mut rng);
    let (b, period) = (3 * 250, 3);
    let p = random_matrix(2, period, &mut rng);
    let x = random_matrix(3, b, &mut rng);
    let mut full = mlp.workspace_with_threads(b, 2);
    for c in 0..b {
        for r in 0..2 {
            full.input_mut()[(r, c)] = p[(r, c % period)];
        }
        for r in 0..3 {
            full.input_mut()[(2 + r, c)] = x[(r, c)];
        }
    }
    mlp.forward(&mut full);
    let mut shared = mlp.forward_workspace_with_prefix(b, 2, period);
    shared.prefix_input_mut().copy_from(&p);
    shared.input_mut().copy_from(&x);
    mlp.forward(&mut shared);
    assert!((full.output() - shared.output()).abs().max() < 1e-5);
}

#[test]
fn forward_only_workspaces_match_and_refuse_backward() {
    let mut rng = rng();
    let mlp = Mlp::new(&[4, 32, 32, 2], &mut rng);
    let b = 3 * BLOCK_COLS + 17;
    let x = random_matrix(4, b, &mut rng);
    let mut train = mlp.workspace_with_threads(b, 2);
    let mut fwd = mlp.forward_workspace(b);
    train.input_mut().copy_from(&x);
    fwd.input_mut().copy_from(&x);
    mlp.forward(&mut train);
    mlp.forward(&mut fwd);
    assert!((train.output() - fwd.output()).abs().max() < 1e-6);
    let d = DMatrix::zeros(2, b);
    let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        mlp.backward(&mut fwd, &d, None, true)
    }));
    assert!(refused.is_err());
}

#[test]
fn exported_weights_are_pytorch_layout() {
    // y = W x + b with W read as [out, in] row-major from the export.
    let mut rng = rng();
    let mlp = Mlp::new(&[3, 2], &mut rng);
    let mut t = Tensors::default();
    mlp.export("net", &mut t);
    let w = t.get("net.0.weight", &[2, 3]).unwrap();
    let bias = t.get("net.0.bias", &[2]).unwrap();
    let mut ws = mlp.workspace(1);
    ws.input_mut().copy_from_slice(&[1.0, -2.0, 0.5]);
    mlp.forward(&mut ws);
    for o in 0..2 {
        let y = w[o * 3] - 2.0 * w[o * 3 + 1] + 0.5 * w[o * 3 + 2] + bias[o];
        assert!((ws.output()[o] - y).abs() < 1e-6);
    }
    let mut back = Mlp::new(&[3, 2], &mut rng);
    back.import("net", &t).unwrap();
    assert_eq!(back.params, mlp.params);
}

#[test]
fn an_import_that_fails_leaves_the_network_as_it_was() {
    let mut rng = rng();
    let mut t = Tensors::default();
    Mlp::new(&[3, 4, 2], &mut rng).export("net", &mut t);
    // The first layer fits, the second is missing its bias.
    let mut partial = Tensors::default();
    for name in ["net.0.weight", "net.0.bias", "net.1.weight"] {
        let (_, shape, data) = t.iter().find(|(n, _, _)| *n == name).unwrap();
        partial.insert(name.to_string(), shape.to_vec(), data.to_vec());
    }
    let mut net = Mlp::new(&[3, 4, 2], &mut rng);
    let before = net.params.clone();
    assert!(net.import("net", &partial).is_err());
    assert_eq!(net.params, before);
}

#[test]
fn concat_rows_interleaves_fields_per_sample() {
    let mut m = DMatrix::zeros(3, 2);
    concat_rows(&mut m, &[(&[1.0, 2.0, 3.0, 4.0], 2), (&[9.0, 8.0], 1)]);
    assert_eq!(m.as_slice(), &[1.0, 2.0, 9.0, 3.0, 4.0, 8.0]);
}
