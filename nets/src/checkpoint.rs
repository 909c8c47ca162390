//! Named f32 (and u64) tensors in the safetensors format (PyTorch reads it with
//! `safetensors.torch.load_file`), written atomically: temporary file, fsync, rename.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {cause}")]
    Io { path: String, cause: std::io::Error },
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
    #[error("tensor `{0}` is neither f32 nor u64, or not the type it is read as")]
    Dtype(String),
    #[error("tensor `{0}` holds non-finite values")]
    NonFinite(String),
    #[error(
        "checkpoint {path} is corrupt: its content checksum is {got:#010x}, it was written \
         with {expected:#010x} (a flipped bit or a partial write)"
    )]
    Checksum {
        path: String,
        expected: u32,
        got: u32,
    },
    #[error("checkpoint {0} carries no content checksum (not written by this project)")]
    NoChecksum(String),
    #[error("checkpoint holds an invalid value: {0}")]
    Invalid(String),
    /// safetensors refuses to write it: above all a header (the metadata) over its 100 MB.
    #[error("checkpoint cannot be serialised: {0}")]
    Serialise(String),
}

/// Metadata key of the content checksum (CRC-32 of names, shapes, data and other metadata).
const CHECKSUM_KEY: &str = "gcrl.crc32";

/// An ordered map of named tensors (shape + row-major f32 data), integer tensors (u64, for
/// ids and lengths f32 cannot hold exactly, in bulk) and string metadata (single counters
/// and the like). A name is either an f32 or a u64 tensor, never both.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tensors {
    map: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    integers: BTreeMap<String, (Vec<usize>, Vec<u64>)>,
    pub metadata: BTreeMap<String, String>,
}

/// The entry `name` of `map`; `other_type`: a tensor of the other type has that name.
fn lookup<'a, T>(
    map: &'a BTreeMap<String, (Vec<usize>, Vec<T>)>,
    other_type: bool,
    name: &str,
) -> Result<&'a (Vec<usize>, Vec<T>), CheckpointError> {
    map.get(name).ok_or_else(|| {
        if other_type {
            CheckpointError::Dtype(name.to_string())
        } else {
            CheckpointError::Missing(name.to_string())
        }
    })
}

impl Tensors {
    pub fn insert(&mut self, name: String, shape: Vec<usize>, data: Vec<f32>) {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "tensor `{name}` shape"
        );
        self.integers.remove(&name);
        self.map.insert(name, (shape, data));
    }

    /// Stores a u64 tensor (replacing an f32 one of the same name).
    pub fn insert_u64(&mut self, name: String, shape: Vec<usize>, data: Vec<u64>) {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "tensor `{name}` shape"
        );
        self.map.remove(&name);
        self.integers.insert(name, (shape, data));
    }

    /// The data of the u64 tensor `name`, whose shape must be `[rows, width]` for some
    /// `rows` (row-major).
    pub fn u64_rows(&self, name: &str, width: usize) -> Result<&[u64], CheckpointError> {
        assert!(width > 0, "u64_rows: rows of width 0");
        let (shape, data) = lookup(&self.integers, self.map.contains_key(name), name)?;
        if !matches!(shape[..], [_, w] if w == width) {
            return Err(CheckpointError::Invalid(format!(
                "tensor `{name}` has shape {shape:?}, expected [rows, {width}]"
            )));
        }
        Ok(data)
    }

    /// Every u64 tensor as (name, shape, data), in name order.
    pub fn iter_u64(&self) -> impl Iterator<Item = (&str, &[usize], &[u64])> {
        (self.integers.iter())
            .map(|(n, (shape, data))| (n.as_str(), shape.as_slice(), data.as_slice()))
    }

    /// Whether a tensor of either type is called `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.map.contains_key(name) || self.integers.contains_key(name)
    }

    pub fn insert_scalar(&mut self, name: &str, value: f32) {
        self.insert(name.to_string(), vec![1], vec![value]);
    }

    /// The data of `name`, which must have exactly `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<&[f32], CheckpointError> {
        let (got, data) = lookup(&self.map, self.integers.contains_key(name), name)?;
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

    /// [`Self::scalar`] within `range`: a value the state it restores cannot hold is an error
    /// naming the tensor.
    pub fn scalar_in(
        &self,
        name: &str,
        range: std::ops::RangeInclusive<f32>,
    ) -> Result<f32, CheckpointError> {
        let v = self.scalar(name)?;
        if !range.contains(&v) {
            return Err(CheckpointError::Invalid(format!(
                "`{name}` = {v:?} lies outside [{:?}, {:?}]",
                range.start(),
                range.end()
            )));
        }
        Ok(v)
    }

    /// A count stored as a scalar (exact up to 2^24): a whole number in `0..=max`.
    pub fn count(&self, name: &str, max: u32) -> Result<u32, CheckpointError> {
        let v = self.scalar_in(name, 0.0..=max as f32)?;
        if v.fract() != 0.0 {
            return Err(CheckpointError::Invalid(format!(
                "`{name}` = {v:?} is not a whole number"
            )));
        }
        Ok(v as u32)
    }

    /// The f32 tensors' names, in order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.map.keys().map(|k| k.as_str())
    }

    /// Every f32 tensor as (name, shape, data), in name order ([`Self::iter_u64`]: the u64
    /// ones).
    pub fn iter(&self) -> impl Iterator<Item = (&str, &[usize], &[f32])> {
        (self.map.iter()).map(|(n, (shape, data))| (n.as_str(), shape.as_slice(), data.as_slice()))
    }

    /// Adds every tensor and metadata entry of `part` under `<prefix>.`, so that several
    /// components' exports share one file without name clashes ([`Self::part`] undoes it).
    pub fn insert_part(&mut self, prefix: &str, part: Tensors) {
        for (name, (shape, data)) in part.map {
            self.insert(format!("{prefix}.{name}"), shape, data);
        }
        for (name, (shape, data)) in part.integers {
            self.insert_u64(format!("{prefix}.{name}"), shape, data);
        }
        for (key, value) in part.metadata {
            self.metadata.insert(format!("{prefix}.{key}"), value);
        }
    }

    /// What [`Self::insert_part`] stored under `prefix`, with the prefix removed.
    pub fn part(&self, prefix: &str) -> Tensors {
        let strip = |name: &str| {
            name.strip_prefix(prefix)?
                .strip_prefix('.')
                .map(str::to_string)
        };
        Tensors {
            map: (self.map.iter())
                .filter_map(|(n, entry)| Some((strip(n)?, entry.clone())))
                .collect(),
            integers: (self.integers.iter())
                .filter_map(|(n, entry)| Some((strip(n)?, entry.clone())))
                .collect(),
            metadata: (self.metadata.iter())
                .filter_map(|(k, v)| Some((strip(k)?, v.clone())))
                .collect(),
        }
    }

    /// Records a ChaCha generator's exact position as metadata `<key>.seed/.stream/.word_pos`.
    pub fn insert_rng(&mut self, key: &str, rng: &rand_chacha::ChaCha8Rng) {
        let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
        self.metadata.insert(format!("{key}.seed"), seed);
        (self.metadata).insert(format!("{key}.stream"), rng.get_stream().to_string());
        (self.metadata).insert(format!("{key}.word_pos"), rng.get_word_pos().to_string());
    }

    /// The generator [`Self::insert_rng`] recorded, at the same position.
    pub fn rng(&self, key: &str) -> Result<rand_chacha::ChaCha8Rng, CheckpointError> {
        use rand::SeedableRng;
        let field = |name: &str| {
            let full = format!("{key}.{name}");
            (self.metadata.get(&full).cloned()).ok_or(CheckpointError::Missing(full))
        };
        let bad = |what: &str| CheckpointError::Invalid(format!("`{key}.{what}`"));
        let hex = field("seed")?;
        if hex.len() != 64 || !hex.is_ascii() {
            return Err(bad("seed"));
        }
        let mut seed = [0u8; 32];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad("seed"))?;
        }
        let mut rng = rand_chacha::ChaCha8Rng::from_seed(seed);
        rng.set_stream(field("stream")?.parse().map_err(|_| bad("stream"))?);
        rng.set_word_pos(field("word_pos")?.parse().map_err(|_| bad("word_pos"))?);
        Ok(rng)
    }

    /// CRC-32 over every tensor (name, shape, data; the u64 ones after the f32 ones, marked
    /// by their type) and every metadata entry but the checksum itself, in name order:
    /// independent of the file's byte layout.
    fn content_checksum(&self) -> u32 {
        fn header(h: &mut crc32fast::Hasher, name: &str, tag: &[u8], shape: &[usize]) {
            h.update(name.as_bytes());
            h.update(tag);
            for d in shape {
                h.update(&(*d as u64).to_le_bytes());
            }
        }
        let mut h = crc32fast::Hasher::new();
        for (name, (shape, data)) in &self.map {
            header(&mut h, name, &[0], shape);
            for v in data {
                h.update(&v.to_le_bytes());
            }
        }
        for (name, (shape, data)) in &self.integers {
            header(&mut h, name, b"\0u64", shape);
            for v in data {
                h.update(&v.to_le_bytes());
            }
        }
        for (k, v) in self.metadata.iter().filter(|(k, _)| *k != CHECKSUM_KEY) {
            h.update(k.as_bytes());
            h.update(&[0]);
            h.update(v.as_bytes());
            h.update(&[0]);
        }
        h.finalize()
    }

    /// The safetensors bytes, with the content checksum in the metadata. A tensor holding a
    /// NaN or an infinity is refused, as [`Self::from_bytes`] would refuse it: nothing is
    /// written that cannot be read back.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        use safetensors::Dtype;
        if let Some((name, _)) =
            (self.map.iter()).find(|(_, (_, d))| d.iter().any(|v| !v.is_finite()))
        {
            return Err(CheckpointError::NonFinite(name.clone()));
        }
        let floats = (self.map.iter()).map(|(n, (s, d))| {
            let bytes = d.iter().flat_map(|v| v.to_le_bytes()).collect();
            (n, Dtype::F32, s, bytes)
        });
        let integers = (self.integers.iter()).map(|(n, (s, d))| {
            let bytes = d.iter().flat_map(|v| v.to_le_bytes()).collect();
            (n, Dtype::U64, s, bytes)
        });
        let bytes: Vec<(&String, Dtype, &Vec<usize>, Vec<u8>)> = floats.chain(integers).collect();
        let views = bytes.iter().map(|(n, dtype, s, d)| {
            (
                n.as_str(),
                safetensors::tensor::TensorView::new(*dtype, s.to_vec(), d)
                    .expect("sizes checked on insert"),
            )
        });
        let mut metadata: std::collections::HashMap<String, String> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        metadata.insert(
            CHECKSUM_KEY.to_string(),
            self.content_checksum().to_string(),
        );
        let mut bytes = safetensors::serialize(views, Some(metadata.clone()))
            .map_err(|e| CheckpointError::Serialise(e.to_string()))?;
        sort_header_metadata(&mut bytes, &metadata);
        Ok(bytes)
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
            if view.dtype() == safetensors::Dtype::U64 {
                let data = (view.data().chunks_exact(8))
                    .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                    .collect();
                out.integers.insert(name, (view.shape().to_vec(), data));
                continue;
            }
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
        // Checked last: a flipped bit in the data would otherwise pass every test above.
        let expected = out
            .metadata
            .remove(CHECKSUM_KEY)
            .ok_or_else(|| CheckpointError::NoChecksum(origin.to_string()))?
            .parse::<u32>()
            .map_err(|_| CheckpointError::NoChecksum(origin.to_string()))?;
        let got = out.content_checksum();
        if got != expected {
            return Err(CheckpointError::Checksum {
                path: origin.to_string(),
                expected,
                got,
            });
        }
        Ok(out)
    }

    /// Writes to `path` atomically (a reader sees the old file or the new one, never half).
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        write_atomically(path, &self.to_bytes()?)
    }

    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.display().to_string(),
            cause: source,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }
}

/// Writes `bytes` to a temporary file beside `path`, waits for the disk, and renames it to
/// `path`: a reader sees the old file or the new one, never half.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = write_beside(path, bytes)?;
    std::fs::rename(&tmp, path).map_err(io_error(path))
}

/// Writes `bytes` to `<path>.tmp` and waits for the disk; returns that path.
fn write_beside(path: &Path, bytes: &[u8]) -> Result<PathBuf, CheckpointError> {
    let tmp = path.with_extension("safetensors.tmp");
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    written.map_err(io_error(&tmp))?;
    Ok(tmp)
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> CheckpointError + '_ {
    move |cause| CheckpointError::Io {
        path: path.display().to_string(),
        cause,
    }
}

/// A checkpoint kept in two generations, `<stem>.safetensors` and the one before it,
/// `<stem>.prev.safetensors`, so that a resume that finds the newest unusable (damaged on
/// the disk, or not one this run can continue from) has the one before to fall back to.
#[derive(Debug, Clone)]
pub struct Generations {
    pub current: PathBuf,
    pub previous: PathBuf,
    /// Where a newest generation that a resume passed over is moved.
    pub rejected: PathBuf,
}

impl Generations {
    pub fn new(dir: &Path, stem: &str) -> Self {
        Self {
            current: dir.join(format!("{stem}.safetensors")),
            previous: dir.join(format!("{stem}.prev.safetensors")),
            rejected: dir.join(format!("{stem}.rejected.safetensors")),
        }
    }

    /// Writes `tensors` as the newest generation; the newest before it becomes the
    /// previous one. The newest file is there throughout (the old one until the new one is
    /// on the disk), and a write that cannot be made (a non-finite value, a full disk)
    /// leaves both generations as they were.
    pub fn save(&self, tensors: &Tensors) -> Result<(), CheckpointError> {
        let tmp = write_beside(&self.current, &tensors.to_bytes()?)?;
        if self.current.exists() {
            // A second name for the newest, then renamed over the previous one: each step
            // leaves a whole previous generation in place.
            let link = self.previous.with_extension("safetensors.tmp");
            let _ = std::fs::remove_file(&link);
            std::fs::hard_link(&self.current, &link)
                .or_else(|_| std::fs::copy(&self.current, &link).map(drop))
                .map_err(io_error(&link))?;
            std::fs::rename(&link, &self.previous).map_err(io_error(&self.previous))?;
        }
        std::fs::rename(&tmp, &self.current).map_err(io_error(&self.current))
    }

    /// The generations on the disk, newest first.
    pub fn present(&self) -> impl Iterator<Item = &Path> {
        [&self.current, &self.previous]
            .into_iter()
            .filter(|p| p.exists())
            .map(|p| p.as_path())
    }

    /// After a resume from `used`: a newer generation it passed over is moved to
    /// [`Self::rejected`], so that the next [`Self::save`] does not push `used` out for it.
    /// Returns where it went, if anything moved.
    pub fn set_aside_newer_than(&self, used: &Path) -> Result<Option<&Path>, CheckpointError> {
        if used != self.previous || !self.current.exists() {
            return Ok(None);
        }
        std::fs::rename(&self.current, &self.rejected).map_err(io_error(&self.current))?;
        Ok(Some(&self.rejected))
    }
}

/// safetensors writes the metadata from a `HashMap`, in an order that changes from process
/// to process; this rewrites it in key order, so that the same tensors give the same file
/// bytes on every run. The header starts `{"__metadata__":{...}` and the sorted object has
/// the same length; if the header does not hold exactly that (another safetensors layout),
/// the bytes stay as they were.
fn sort_header_metadata(bytes: &mut [u8], metadata: &std::collections::HashMap<String, String>) {
    const PREFIX: &[u8] = br#"{"__metadata__":"#;
    let sorted: BTreeMap<String, String> = metadata.clone().into_iter().collect();
    let Ok(json) = serde_json::to_vec(&sorted) else {
        return;
    };
    let start = 8 + PREFIX.len();
    let Some(old) = bytes.get(start..start + json.len()) else {
        return;
    };
    let same_entries =
        serde_json::from_slice::<BTreeMap<String, String>>(old).is_ok_and(|m| m == sorted);
    if bytes[8..start] == *PREFIX && same_entries {
        bytes[start..start + json.len()].copy_from_slice(&json);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::tests::rng;
    use crate::Mlp;

    #[test]
    fn the_same_tensors_give_the_same_bytes() {
        let mut t = Tensors::default();
        t.insert("w".into(), vec![2], vec![1.0, -2.0]);
        for (k, v) in [
            ("updates", "12"),
            ("step", "3"),
            ("rng.seed", "ab"),
            ("a \"b\"", "é"),
        ] {
            t.metadata.insert(k.into(), v.into());
        }
        // Each serialisation builds a new HashMap for safetensors, with its own order.
        let first = t.to_bytes().unwrap();
        for _ in 0..20 {
            assert_eq!(t.clone().to_bytes().unwrap(), first);
        }
        let back = Tensors::from_bytes(&first, "memory").unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn u64_tensors_round_trip_exactly_and_are_never_read_as_f32() {
        let mut t = Tensors::default();
        let ids = vec![u64::MAX, 1 << 53 | 1, 0, 7, 8, 9];
        t.insert_u64("ids".into(), vec![3, 2], ids.clone());
        t.insert_u64("none".into(), vec![0, 4], vec![]);
        t.insert_scalar("x", 1.0);
        let back = Tensors::from_bytes(&t.to_bytes().unwrap(), "memory").unwrap();
        assert_eq!(back, t);
        assert_eq!(back.u64_rows("ids", 2).unwrap(), ids);
        assert!(back.u64_rows("none", 4).unwrap().is_empty());
        assert!(back.contains("ids") && back.contains("x") && !back.contains("y"));
        let err = back.u64_rows("ids", 3).unwrap_err();
        assert!(
            err.to_string().contains("[3, 2], expected [rows, 3]"),
            "{err}"
        );
        assert!(matches!(
            back.get("ids", &[3, 2]),
            Err(CheckpointError::Dtype(_))
        ));
        assert!(matches!(
            back.u64_rows("x", 1),
            Err(CheckpointError::Dtype(_))
        ));
        assert!(matches!(
            back.u64_rows("y", 1),
            Err(CheckpointError::Missing(_))
        ));
        // One name holds one tensor: the later insert replaces the other type.
        t.insert_scalar("ids", 2.0);
        assert!(t.u64_rows("ids", 2).is_err() && t.scalar("ids").unwrap() == 2.0);
        t.insert_u64("x".into(), vec![1, 1], vec![5]);
        assert!(t.get("x", &[1]).is_err() && t.u64_rows("x", 1).unwrap() == [5]);
        let mut whole = Tensors::default();
        // Names of the other type than the part's: replaced, not kept beside them.
        whole.insert_scalar("replay.x", 3.0);
        whole.insert_u64("replay.ids".into(), vec![1], vec![1]);
        whole.insert_part("replay", t.clone());
        assert_eq!(whole.part("replay"), t);
        assert_eq!(
            Tensors::from_bytes(&whole.to_bytes().unwrap(), "m").unwrap(),
            whole
        );
    }

    /// Files written before u64 tensors existed still verify: with none, the checksum is
    /// the CRC-32 over each tensor's name, a 0 byte, its shape and data, then the metadata.
    #[test]
    fn the_checksum_of_f32_only_tensors_is_the_original_layout() {
        let mut t = Tensors::default();
        t.insert("w".into(), vec![2], vec![1.0, -2.0]);
        t.metadata.insert("k".into(), "v".into());
        let mut expected = Vec::new();
        expected.extend(b"w\0");
        expected.extend(2u64.to_le_bytes());
        expected.extend(1f32.to_le_bytes());
        expected.extend((-2f32).to_le_bytes());
        expected.extend(b"k\0v\0");
        assert_eq!(t.content_checksum(), crc32fast::hash(&expected));
    }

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
    fn bounded_scalars_and_counts_refuse_what_their_state_cannot_hold() {
        let mut t = Tensors::default();
        for (name, v) in [("a", 0.5), ("b", 3.0), ("c", 2.5), ("d", -1.0), ("e", 4.0)] {
            t.insert_scalar(name, v);
        }
        assert_eq!(t.scalar_in("a", 0.5..=1.0).unwrap(), 0.5);
        assert_eq!(t.count("b", 3).unwrap(), 3);
        assert_eq!(t.count("b", 4).unwrap(), 3);
        for (err, named) in [
            (
                t.scalar_in("a", 0.6..=1.0).unwrap_err(),
                "`a` = 0.5 lies outside [0.6, 1.0]",
            ),
            (
                t.count("b", 2).unwrap_err(),
                "`b` = 3.0 lies outside [0.0, 2.0]",
            ),
            (
                t.count("c", 9).unwrap_err(),
                "`c` = 2.5 is not a whole number",
            ),
            (
                t.count("d", 9).unwrap_err(),
                "`d` = -1.0 lies outside [0.0, 9.0]",
            ),
        ] {
            assert!(matches!(err, CheckpointError::Invalid(_)), "{err}");
            assert!(err.to_string().contains(named), "{err}");
        }
        assert!(matches!(t.count("f", 9), Err(CheckpointError::Missing(_))));
    }

    #[test]
    fn a_non_finite_tensor_is_refused_before_anything_is_written() {
        let path = std::env::temp_dir().join(format!("nets-nan-{}.st", std::process::id()));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut t = Tensors::default();
            t.insert("ok".into(), vec![2], vec![1.0, 2.0]);
            t.insert("critic.0.weight".into(), vec![3], vec![0.5, bad, 0.5]);
            let err = t.save(&path).unwrap_err();
            assert!(
                matches!(&err, CheckpointError::NonFinite(n) if n == "critic.0.weight"),
                "{err}"
            );
            assert!(!path.exists() && !path.with_extension("safetensors.tmp").exists());
        }
    }

    #[test]
    fn metadata_beyond_what_safetensors_writes_is_an_error_not_a_panic() {
        let mut t = Tensors::default();
        t.insert_scalar("x", 1.0);
        t.metadata.insert("episodes".into(), "0".repeat(101 << 20));
        let path = std::env::temp_dir().join(format!("nets-huge-{}.st", std::process::id()));
        let err = t.save(&path).unwrap_err();
        assert!(matches!(err, CheckpointError::Serialise(_)), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn parts_and_generators_round_trip() {
        use rand::{RngCore, SeedableRng};
        let mut rng = rng();
        let mut policy = Tensors::default();
        Mlp::new(&[3, 4, 2], &mut rng).export("policy", &mut policy);
        policy.metadata.insert("updates".into(), "7".into());
        let mut generator = rand_chacha::ChaCha8Rng::seed_from_u64(99);
        generator.set_stream(5);
        generator.next_u64();
        policy.insert_rng("rng", &generator);
        let mut whole = Tensors::default();
        whole.insert_part("learner", policy.clone());
        whole.insert_part("learner_extra", Tensors::default());
        whole.insert_scalar("learner", 1.0); // a name equal to the prefix is not part of it
        let back = Tensors::from_bytes(&whole.to_bytes().unwrap(), "x").unwrap();
        assert_eq!(back.part("learner"), policy);
        assert!(back.part("nothing").names().next().is_none());
        let mut restored = back.part("learner").rng("rng").unwrap();
        assert_eq!(restored.next_u64(), generator.next_u64());
        assert!(matches!(
            back.rng("rng"),
            Err(CheckpointError::Missing(key)) if key == "rng.seed"
        ));
        let mut bad = policy.clone();
        bad.metadata.insert("rng.word_pos".into(), "x".into());
        assert!(matches!(bad.rng("rng"), Err(CheckpointError::Invalid(_))));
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
        let bytes = t.to_bytes().unwrap();
        assert!(Tensors::from_bytes(&bytes[..bytes.len() - 3], "x").is_err());
    }

    #[test]
    fn truncated_and_bit_flipped_files_are_refused() {
        let mut rng = rng();
        let mut t = Tensors::default();
        Mlp::new(&[3, 4, 2], &mut rng).export("policy", &mut t);
        t.insert_u64("ids".into(), vec![2, 2], vec![0, 1, u64::MAX, 1 << 40]);
        t.metadata.insert("updates".into(), "42".into());
        let bytes = t.to_bytes().unwrap();
        assert_eq!(Tensors::from_bytes(&bytes, "ok").unwrap(), t);
        // Every truncation is refused.
        for cut in [1, 7, bytes.len() / 2, bytes.len() - 1] {
            assert!(
                Tensors::from_bytes(&bytes[..cut], "cut").is_err(),
                "cut at {cut}"
            );
        }
        // A flipped bit anywhere in the data section is a checksum error; in the header it is
        // a format error or a checksum error, never silently accepted.
        let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize + 8;
        for i in (header_len..bytes.len()).step_by(5) {
            for bit in [0, 3, 7] {
                let mut flipped = bytes.clone();
                flipped[i] ^= 1 << bit;
                match Tensors::from_bytes(&flipped, "flipped") {
                    Err(CheckpointError::Checksum { .. }) | Err(CheckpointError::NonFinite(_)) => {}
                    other => panic!("byte {i} bit {bit}: {other:?}"),
                }
            }
        }
        let mut flipped = bytes.clone();
        let digit = bytes
            .windows(2)
            .position(|w| w == b"42")
            .expect("the metadata is in the header");
        flipped[digit] = b'5';
        assert!(matches!(
            Tensors::from_bytes(&flipped, "meta"),
            Err(CheckpointError::Checksum { .. })
        ));
        let err = Tensors::from_bytes(&flipped, "run/learner.safetensors").unwrap_err();
        assert!(err.to_string().contains("run/learner.safetensors"), "{err}");
    }

    #[test]
    fn generations_keep_the_one_before_and_a_failed_write_moves_nothing() {
        let dir = std::env::temp_dir().join(format!("gcrl-generations-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let g = Generations::new(&dir, "learner");
        assert_eq!(g.present().count(), 0);
        let version = |v: f32| {
            let mut t = Tensors::default();
            t.insert_scalar("v", v);
            t
        };
        let read = |p: &Path| Tensors::load(p).unwrap().scalar("v").unwrap();
        g.save(&version(1.0)).unwrap();
        assert_eq!(g.present().collect::<Vec<_>>(), [g.current.as_path()]);
        g.save(&version(2.0)).unwrap();
        g.save(&version(3.0)).unwrap();
        let present: Vec<_> = g.present().collect();
        assert_eq!(present, [g.current.as_path(), g.previous.as_path()]);
        assert_eq!((read(&g.current), read(&g.previous)), (3.0, 2.0));
        let err = g.save(&version(f32::NAN)).unwrap_err();
        assert!(matches!(err, CheckpointError::NonFinite { .. }), "{err}");
        assert_eq!((read(&g.current), read(&g.previous)), (3.0, 2.0));
        // A write the disk refuses (here its temporary file's name taken by a folder).
        let tmp = g.current.with_extension("safetensors.tmp");
        std::fs::create_dir(&tmp).unwrap();
        let err = g.save(&version(9.0)).unwrap_err();
        assert!(matches!(err, CheckpointError::Io { .. }), "{err}");
        assert_eq!((read(&g.current), read(&g.previous)), (3.0, 2.0));
        std::fs::remove_dir(&tmp).unwrap();
        // A resume from the previous generation sets the newest aside: the next save keeps
        // the one resumed from as the previous.
        assert_eq!(g.set_aside_newer_than(&g.current).unwrap(), None);
        assert_eq!(
            g.set_aside_newer_than(&g.previous).unwrap(),
            Some(g.rejected.as_path())
        );
        assert_eq!(read(&g.rejected), 3.0);
        g.save(&version(4.0)).unwrap();
        assert_eq!((read(&g.current), read(&g.previous)), (4.0, 2.0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
