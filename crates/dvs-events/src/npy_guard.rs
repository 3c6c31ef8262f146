//! Checks of the `.npy` headers inside an npz file before `ndarray-npy` reads them: a
//! shape whose axes multiply past `isize` makes it panic (an unwrap on ndarray's
//! `ShapeError`), and one claiming 10^12 rows makes it allocate them. Each array's shape
//! must multiply without overflow to at most the bytes its zip entry says it holds, and
//! the entries together may expand to at most 50 times the file (or 512 MiB).

use crate::error::{Error, Location, Result};
use std::io::Read;
use std::path::Path;

/// An npz may expand to at most this many times its size, or [`MIN_EXPANDED`].
const MAX_EXPANSION: u64 = 50;
/// The expansion any npz may reach, whatever its size: 512 MiB.
const MIN_EXPANDED: u64 = 512 << 20;

/// The longest `.npy` header read (NumPy writes about 128 bytes).
const MAX_HEADER: usize = 1 << 16;

fn corrupt(path: &Path, entry: &str, reason: String) -> Error {
    Error::corrupt(path, Location::Byte(0), format!("array {entry}: {reason}"))
}

/// The shape tuple of a `.npy` header dict such as
/// `{'descr': '<i8', 'fortran_order': False, 'shape': (3, 4), }`.
fn shape_of(dict: &str) -> Option<Vec<u64>> {
    let rest = &dict[dict.find("'shape'")? + 7..];
    let open = rest.find('(')?;
    let close = rest[open..].find(')')? + open;
    rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse().ok())
        .collect()
}

/// Verifies every `.npy` entry of the npz at `path` (see the module docs).
pub(crate) fn check_npz_shapes(path: &Path) -> Result<()> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = f.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut zip = zip::ZipArchive::new(f)
        .map_err(|e| Error::corrupt(path, Location::Byte(0), format!("npz: {e}")))?;
    // A zip bomb: entries that expand far beyond the file. Recordings compress a few
    // times at most; the bound leaves room for ground truth that is mostly zeros.
    let total: u64 = (0..zip.len())
        .filter_map(|i| zip.by_index_raw(i).ok().map(|e| e.size()))
        .fold(0u64, u64::saturating_add);
    let bound = MAX_EXPANSION.saturating_mul(file_len).max(MIN_EXPANDED);
    if total > bound {
        return Err(Error::corrupt(
            path,
            Location::Byte(0),
            format!(
                "npz of {file_len} bytes expands to {total} bytes, more than {bound} \
                 (max({MAX_EXPANSION} x its size, {} MiB)): a zip bomb, or not a recording",
                MIN_EXPANDED >> 20
            ),
        ));
    }
    for i in 0..zip.len() {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| Error::corrupt(path, Location::Byte(0), format!("npz entry {i}: {e}")))?;
        let name = entry.name().to_string();
        let size = entry.size();
        let mut pre = [0u8; 12];
        let got = read_up_to(&mut entry, &mut pre).map_err(|e| Error::io(path, e))?;
        if got < 10 || &pre[..6] != b"\x93NUMPY" {
            continue; // not an array: ndarray-npy reports it if it is asked for
        }
        let (len, start) = match pre[6] {
            1 => (u16::from_le_bytes([pre[8], pre[9]]) as usize, 10),
            _ => (
                u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]]) as usize,
                12,
            ),
        };
        if len > MAX_HEADER {
            return Err(corrupt(path, &name, format!("header of {len} bytes")));
        }
        let mut dict = pre[start..got].to_vec();
        let mut tail = vec![0u8; len.saturating_sub(dict.len())];
        let n = read_up_to(&mut entry, &mut tail).map_err(|e| Error::io(path, e))?;
        dict.extend_from_slice(&tail[..n]);
        let dict = String::from_utf8_lossy(&dict);
        let shape = shape_of(&dict)
            .ok_or_else(|| corrupt(path, &name, format!("no readable shape in {dict:?}")))?;
        // Every element takes at least a byte; axes of length zero hide the others from
        // the element count, not from ndarray's stride check.
        let fits = product(shape.iter()).is_some_and(|e| e <= size)
            && product(shape.iter().filter(|&&d| d > 0)).is_some_and(|p| p <= isize::MAX as u64);
        if !fits {
            return Err(corrupt(
                path,
                &name,
                format!("shape {shape:?} does not fit the entry's {size} bytes"),
            ));
        }
    }
    Ok(())
}

/// The product of `dims`, `None` on overflow.
fn product<'a>(dims: impl Iterator<Item = &'a u64>) -> Option<u64> {
    dims.copied().try_fold(1u64, u64::checked_mul)
}

/// Reads until `buf` is full or the reader ends; returns the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    #[test]
    fn shapes_are_read_from_numpy_headers() {
        let d = "{'descr': '<i8', 'fortran_order': False, 'shape': (3, 4), }";
        assert_eq!(super::shape_of(d), Some(vec![3, 4]));
        assert_eq!(super::shape_of("{'shape': (7,), }"), Some(vec![7]));
        assert_eq!(super::shape_of("{'shape': (), }"), Some(vec![]));
        assert_eq!(super::shape_of("{'shape': (x,), }"), None);
    }
}
