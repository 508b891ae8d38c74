//! Run outputs, written atomically: each file goes to a temporary file in the same
//! directory, is flushed to disk, and is renamed into place, and the directory is
//! flushed too; a killed run (or a crashed machine) never leaves a half-written file
//! under a real name.

use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::Path;

/// Whether `name` is a temporary file [`write_atomic`] left behind for `file`.
pub fn is_temporary_of(name: &str, file: &str) -> bool {
    name.strip_prefix('.')
        .and_then(|n| n.strip_prefix(file))
        .is_some_and(|rest| rest.starts_with('.') && rest.ends_with(".tmp"))
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_into_place(path, bytes, true).map(|_| ())
}

/// Whether a file could be written at `path` ([`write_atomic`]): its folder
/// exists and takes a file, and `path` is not a folder. Writes nothing that stays.
pub fn check_writable(path: &Path) -> Result<()> {
    if path.is_dir() {
        bail!("{} is a folder, not a file", path.display());
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        bail!(
            "cannot write {}: there is no folder {}",
            path.display(),
            dir.display()
        );
    }
    // The error's kind only: its own text names the probe's hidden file.
    tempfile::Builder::new()
        .prefix(".confluent-check.")
        .tempfile_in(dir)
        .map(drop)
        .map_err(|e| {
            let why = std::io::Error::from(e.kind());
            anyhow::anyhow!("cannot write {} ({}): {why}", path.display(), dir.display())
        })
}

/// Writes `bytes` to `path` atomically unless `path` exists (checked and created in
/// one step, so of several processes creating it at once exactly one does). Returns
/// whether it wrote.
pub fn write_new(path: &Path, bytes: &[u8]) -> Result<bool> {
    write_into_place(path, bytes, false)
}

fn write_into_place(path: &Path, bytes: &[u8], clobber: bool) -> Result<bool> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let mut builder = tempfile::Builder::new();
    // Results are for others to read too: the usual 0644 under the umask, not the
    // temporary file's private 0600.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    let mut tmp = builder
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(dir)
        .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
    // The file's own error, named by the file written: the temporary file's
    // wrapper would add its hidden name.
    let file = tmp.as_file_mut();
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .with_context(|| format!("writing {}", path.display()))?;
    if clobber {
        tmp.persist(path)
            .map_err(|e| e.error)
            .with_context(|| format!("renaming into {}", path.display()))?;
    } else {
        match tmp.persist_noclobber(path) {
            Ok(_) => {}
            Err(e) if e.error.kind() == std::io::ErrorKind::AlreadyExists => return Ok(false),
            Err(e) => {
                return Err(e.error).with_context(|| format!("renaming into {}", path.display()));
            }
        }
    }
    // The rename is durable only once the directory itself is on disk (a unix
    // notion: elsewhere a directory cannot be opened to flush it).
    #[cfg(unix)]
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("flushing {}", dir.display()))?;
    Ok(true)
}

/// A NumPy `.npy` file of little-endian f64 with the given shape (C order).
pub fn npy_f64(shape: &[usize], data: &[f64]) -> Result<Vec<u8>> {
    anyhow::ensure!(
        shape.iter().product::<usize>() == data.len(),
        "npy shape {shape:?} does not match {} values",
        data.len()
    );
    use npyz::WriterBuilder;
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut out = Vec::with_capacity(128 + 8 * data.len());
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&shape)
        .writer(&mut out)
        .begin_nd()?;
    w.extend(data.iter().copied())?;
    w.finish()?;
    Ok(out)
}

/// A one-dimensional `.npy` file of `i32` (little-endian `<i4`).
pub fn npy_i32(data: &[i32]) -> Result<Vec<u8>> {
    use npyz::WriterBuilder;
    let mut out = Vec::with_capacity(128 + 4 * data.len());
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[data.len() as u64])
        .writer(&mut out)
        .begin_nd()?;
    w.extend(data.iter().copied())?;
    w.finish()?;
    Ok(out)
}

/// Reads an f64 `.npy` file: its shape and values. Errors name the file.
pub fn read_npy_f64(path: &Path) -> Result<(Vec<usize>, Vec<f64>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let f =
        npyz::NpyFile::new(&bytes[..]).with_context(|| format!("parsing {}", path.display()))?;
    let shape = f.shape().iter().map(|&d| d as usize).collect();
    let data = f
        .into_vec::<f64>()
        .with_context(|| format!("{}: expected f64 values", path.display()))?;
    Ok((shape, data))
}

/// An `.npy` array of i32 (e.g. a run's cluster labels): its shape and values.
pub fn read_npy_i32(path: &Path) -> Result<(Vec<usize>, Vec<i32>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let f =
        npyz::NpyFile::new(&bytes[..]).with_context(|| format!("parsing {}", path.display()))?;
    let shape = f.shape().iter().map(|&d| d as usize).collect();
    let data = f
        .into_vec::<i32>()
        .with_context(|| format!("{}: expected i32 values", path.display()))?;
    Ok((shape, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trips_through_the_reader() {
        for shape in [vec![5usize], vec![3, 2], vec![0]] {
            let data: Vec<f64> = (0..shape.iter().product::<usize>())
                .map(|i| i as f64 * 0.1 - 1e-300)
                .collect();
            let b = npy_f64(&shape, &data).unwrap();
            assert_eq!(&b[..6], b"\x93NUMPY");
            let f = npyz::NpyFile::new(&b[..]).unwrap();
            let s: Vec<usize> = f.shape().iter().map(|&d| d as usize).collect();
            assert_eq!(s, shape);
            assert_eq!(f.into_vec::<f64>().unwrap(), data);
        }
        let e = npy_f64(&[3], &[1.0]).unwrap_err().to_string();
        assert!(e.contains("shape [3] does not match 1 values"), "{e}");
    }

    #[test]
    fn atomic_write_replaces_whole_file() {
        let dir = std::env::temp_dir().join(format!("confluent-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            // As a plain File::create would make it (0666 under the umask), less
            // the write bits for others.
            let plain = dir.join("plain");
            std::fs::File::create(&plain).unwrap();
            let want = std::fs::metadata(&plain).unwrap().permissions().mode() & 0o644;
            std::fs::remove_file(&plain).unwrap();
            let mode = std::fs::metadata(&p).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, want, "{mode:o}");
        }
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file is left");
        assert!(is_temporary_of(".a.txt.Xy12ab.tmp", "a.txt"));
        assert!(!is_temporary_of(".a.txt", "a.txt") && !is_temporary_of("a.txt.x.tmp", "a.txt"));
        let e = write_atomic(&dir.join("missing/b.txt"), b"x").unwrap_err();
        let io = e.downcast_ref::<std::io::Error>().map(|e| e.kind());
        assert_eq!(io, Some(std::io::ErrorKind::NotFound), "{e:#}");
        assert!(format!("{e:#}").contains("missing"), "{e:#}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
