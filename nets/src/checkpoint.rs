//! Named f32 tensors in the safetensors format (PyTorch reads it with
//! `safetensors.torch.load_file`), written atomically: temporary file, fsync, rename.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("checkpoint {path} is not a valid safetensors file: {message}")]
    Format { path: String, message: String },
    #[error("checkpoint lacks tensor `{0}`")]
    Missing(String),
    #[error("tensor `{name}` has shape {got:?}, expected {expected:?}")]
    Shape {
        name: String,
        got: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("tensor `{0}` is not f32")]
    Dtype(String),
    #[error("tensor `{0}` holds non-finite values")]
    NonFinite(String),
}

/// An ordered map of named tensors (shape + row-major f32 data), plus string metadata
/// (counters and the like, which f32 cannot hold exactly).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tensors {
    map: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    pub metadata: BTreeMap<String, String>,
}

impl Tensors {
    pub fn insert(&mut self, name: String, shape: Vec<usize>, data: Vec<f32>) {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "tensor `{name}` shape"
        );
        self.map.insert(name, (shape, data));
    }

    pub fn insert_scalar(&mut self, name: &str, value: f32) {
        self.insert(name.to_string(), vec![1], vec![value]);
    }

    /// The data of `name`, which must have exactly `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<&[f32], CheckpointError> {
        let (got, data) = self
            .map
            .get(name)
            .ok_or_else(|| CheckpointError::Missing(name.to_string()))?;
        if got != shape {
            return Err(CheckpointError::Shape {
                name: name.to_string(),
                got: got.clone(),
                expected: shape.to_vec(),
            });
        }
        Ok(data)
    }

    pub fn scalar(&self, name: &str) -> Result<f32, CheckpointError> {
        Ok(self.get(name, &[1])?[0])
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.map.keys().map(|k| k.as_str())
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .map
            .iter()
            .map(|(n, (s, d))| {
                (
                    n.clone(),
                    s.clone(),
                    d.iter().flat_map(|v| v.to_le_bytes()).collect(),
                )
            })
            .collect();
        let views = bytes.iter().map(|(n, s, d)| {
            (
                n.as_str(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), d)
                    .expect("sizes checked on insert"),
            )
        });
        let metadata = (!self.metadata.is_empty()).then(|| {
            self.metadata
                .iter()
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect()
        });
        safetensors::serialize(views, metadata).expect("in-memory serialisation cannot fail")
    }

    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self, CheckpointError> {
        let st =
            safetensors::SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Format {
                path: origin.to_string(),
                message: e.to_string(),
            })?;
        let mut out = Tensors::default();
        if let Ok((_, meta)) = safetensors::SafeTensors::read_metadata(bytes) {
            if let Some(m) = meta.metadata() {
                out.metadata = m.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
            }
        }
        for (name, view) in st.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(CheckpointError::Dtype(name));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if data.iter().any(|v| !v.is_finite()) {
                return Err(CheckpointError::NonFinite(name));
            }
            out.map.insert(name, (view.shape().to_vec(), data));
        }
        Ok(out)
    }

    /// Writes to `path` atomically (a reader sees the old file or the new one, never half).
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.display().to_string(),
            source,
        };
        let tmp = path.with_extension("safetensors.tmp");
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&self.to_bytes()).map_err(io)?;
        f.sync_all().map_err(io)?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::tests::rng;
    use crate::Mlp;

    #[test]
    fn mlp_round_trips_through_a_file() {
        let mut rng = rng();
        let a = Mlp::new(&[3, 4, 2], &mut rng);
        let mut t = Tensors::default();
        a.export("policy", &mut t);
        t.insert_scalar("log_alpha", -1.5);
        t.metadata.insert("updates".into(), "123456789".into());
        let dir = std::env::temp_dir().join(format!("nets-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.safetensors");
        t.save(&path).unwrap();
        let back = Tensors::load(&path).unwrap();
        let mut b = Mlp::new(&[3, 4, 2], &mut rng);
        assert_ne!(a, b);
        b.import("policy", &back).unwrap();
        assert_eq!(a, b);
        assert_eq!(back.scalar("log_alpha").unwrap(), -1.5);
        assert_eq!(back.metadata["updates"], "123456789");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn wrong_shapes_missing_tensors_and_garbage_are_errors() {
        let mut rng = rng();
        let a = Mlp::new(&[3, 4, 2], &mut rng);
        let mut t = Tensors::default();
        a.export("policy", &mut t);
        let mut wider = Mlp::new(&[3, 5, 2], &mut rng);
        assert!(matches!(
            wider.import("policy", &t),
            Err(CheckpointError::Shape { .. })
        ));
        assert!(matches!(
            wider.import("critic", &t),
            Err(CheckpointError::Missing(_))
        ));
        assert!(matches!(
            Tensors::from_bytes(b"not a checkpoint", "x"),
            Err(CheckpointError::Format { .. })
        ));
        let bytes = t.to_bytes();
        assert!(Tensors::from_bytes(&bytes[..bytes.len() - 3], "x").is_err());
    }
}
