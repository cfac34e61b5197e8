//! BatchNorm folding (contract §2): an inference-mode `BatchNorm1d` after a linear map
//! `y = W x (+ b)` is `y' = s (W x + b - mean) + beta` with `s = gamma / sqrt(var + eps)`,
//! i.e. a linear map with `W' = s W`, `b' = s (b - mean) + beta`. Computed in f64.

/// PyTorch's BatchNorm default epsilon.
pub const BN_EPS: f64 = 1e-5;

/// The four BatchNorm1d vectors.
#[derive(Debug, Clone, Copy)]
pub struct BatchNorm<'a> {
    pub weight: &'a [f32],
    pub bias: &'a [f32],
    pub running_mean: &'a [f32],
    pub running_var: &'a [f32],
}

/// Errors: a length that does not match `out`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("batch-norm fold: {0}")]
pub struct FoldError(pub String);

/// Folds `bn` into `w` (`[out][inp]`, row-major) and optional bias `b`; returns `(W', b')`.
pub fn fold_bn(
    w: &[f32],
    out: usize,
    inp: usize,
    b: Option<&[f32]>,
    bn: &BatchNorm<'_>,
) -> Result<(Vec<f32>, Vec<f32>), FoldError> {
    if w.len() != out * inp {
        return Err(FoldError(format!(
            "weight has {} elements, expected {out}x{inp}",
            w.len()
        )));
    }
    for (name, v) in [
        ("weight", bn.weight),
        ("bias", bn.bias),
        ("running_mean", bn.running_mean),
        ("running_var", bn.running_var),
    ] {
        if v.len() != out {
            return Err(FoldError(format!(
                "bn {name} has {} elements, expected {out}",
                v.len()
            )));
        }
    }
    if let Some(b) = b {
        if b.len() != out {
            return Err(FoldError(format!(
                "bias has {} elements, expected {out}",
                b.len()
            )));
        }
    }
    let mut wf = Vec::with_capacity(w.len());
    let mut bf = Vec::with_capacity(out);
    for o in 0..out {
        let s = bn.weight[o] as f64 / (bn.running_var[o] as f64 + BN_EPS).sqrt();
        for i in 0..inp {
            wf.push((w[o * inp + i] as f64 * s) as f32);
        }
        let b0 = b.map(|b| b[o] as f64).unwrap_or(0.0);
        bf.push(((b0 - bn.running_mean[o] as f64) * s + bn.bias[o] as f64) as f32);
    }
    Ok((wf, bf))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fold_matches_sequential_application() {
        let w = [1.0f32, 2.0, -1.0, 0.5, 0.0, 3.0];
        let b = [0.1f32, -0.2];
        let bn = BatchNorm {
            weight: &[2.0, 0.5],
            bias: &[0.3, -0.1],
            running_mean: &[0.2, 1.0],
            running_var: &[4.0, 0.25],
        };
        let (wf, bf) = fold_bn(&w, 2, 3, Some(&b), &bn).unwrap();
        let x = [0.7f64, -1.3, 2.0];
        for o in 0..2 {
            let y: f64 = (0..3).map(|i| w[o * 3 + i] as f64 * x[i]).sum::<f64>() + b[o] as f64;
            let ybn = (y - bn.running_mean[o] as f64) / (bn.running_var[o] as f64 + 1e-5).sqrt()
                * bn.weight[o] as f64
                + bn.bias[o] as f64;
            let yf: f64 = (0..3).map(|i| wf[o * 3 + i] as f64 * x[i]).sum::<f64>() + bf[o] as f64;
            assert!((ybn - yf).abs() < 1e-5, "{ybn} {yf}");
        }
        assert!(fold_bn(&w, 2, 2, None, &bn).is_err());
    }
}
