//! GSD files: the binary trajectory format of HOOMD-blue, read by the `gsd` Python
//! package, freud, OVITO and VMD. Written here from the GSD 2.x file-layer
//! specification and the HOOMD schema 1.4.
//!
//! The file layer is a 256-byte header, an index block of 32-byte entries (one per
//! chunk: frame, rows N, file location, columns M, name id, type), a name list
//! (names separated by 0 bytes) and the chunks' raw little-endian data. The index is
//! sorted by frame, then by name id; its first entry of location 0 ends it. This
//! writer appends a frame's data first and its index entries after, so a process
//! killed at any point leaves a file whose index names only whole frames (what the
//! specification's readers expect: they read up to the first empty entry). The
//! index is copied to a larger block at the end of the file when it fills, and the
//! header is switched to the copy only once the copy is written, so a kill there
//! leaves the old index valid.
//!
//! [`Writer::reopen`] keeps the first frames of a file and drops the rest, so that
//! a resumed run continues the file where its checkpoint stands.

use anyhow::{Context, Result, anyhow, bail, ensure};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

const MAGIC: u64 = 0x65DF_65DF_65DF_65DF;
const HEADER_BYTES: u64 = 256;
const ENTRY_BYTES: u64 = 32;
/// The name list is allocated in segments of this many bytes.
const NAME_SEGMENT: u64 = 64;
/// The file-layer version written: 2.1 (`0xaaaabbbb` is `aaaa.bbbb`).
const GSD_VERSION: u32 = (2 << 16) | 1;
/// Index entries of a new file (grown by doubling).
const INITIAL_ENTRIES: u64 = 128;

/// The HOOMD schema's name and the version written, 1.4.
pub const HOOMD_SCHEMA: (&str, u32) = ("hoomd", (1 << 16) | 4);

/// The type of a chunk's values, numbered as the specification numbers them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Type {
    /// uint8
    U8 = 1,
    /// uint16
    U16,
    /// uint32
    U32,
    /// uint64
    U64,
    /// int8
    I8,
    /// int16
    I16,
    /// int32
    I32,
    /// int64
    I64,
    /// float32
    F32,
    /// float64
    F64,
    /// UTF-8 text
    Char,
}

impl Type {
    fn from_code(c: u8) -> Option<Self> {
        use Type::*;
        [U8, U16, U32, U64, I8, I16, I32, I64, F32, F64, Char]
            .get(usize::from(c).checked_sub(1)?)
            .copied()
    }

    /// Bytes per value.
    pub fn size(self) -> u64 {
        use Type::*;
        match self {
            U8 | I8 | Char => 1,
            U16 | I16 => 2,
            U32 | I32 | F32 => 4,
            U64 | I64 | F64 => 8,
        }
    }
}

/// A chunk's values (the types this crate writes and reads back).
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    /// uint8
    U8(Vec<u8>),
    /// uint32
    U32(Vec<u32>),
    /// uint64
    U64(Vec<u64>),
    /// int32
    I32(Vec<i32>),
    /// float32
    F32(Vec<f32>),
    /// float64
    F64(Vec<f64>),
}

impl Data {
    /// The type of the values.
    pub fn kind(&self) -> Type {
        match self {
            Data::U8(_) => Type::U8,
            Data::U32(_) => Type::U32,
            Data::U64(_) => Type::U64,
            Data::I32(_) => Type::I32,
            Data::F32(_) => Type::F32,
            Data::F64(_) => Type::F64,
        }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Data::U8(v) => v.len(),
            Data::U32(v) => v.len(),
            Data::U64(v) => v.len(),
            Data::I32(v) => v.len(),
            Data::F32(v) => v.len(),
            Data::F64(v) => v.len(),
        }
    }

    /// Whether there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn append_le(&self, out: &mut Vec<u8>) {
        match self {
            Data::U8(v) => out.extend_from_slice(v),
            Data::U32(v) => v.iter().for_each(|x| out.extend(x.to_le_bytes())),
            Data::U64(v) => v.iter().for_each(|x| out.extend(x.to_le_bytes())),
            Data::I32(v) => v.iter().for_each(|x| out.extend(x.to_le_bytes())),
            Data::F32(v) => v.iter().for_each(|x| out.extend(x.to_le_bytes())),
            Data::F64(v) => v.iter().for_each(|x| out.extend(x.to_le_bytes())),
        }
    }

    fn from_le(kind: Type, bytes: &[u8]) -> Option<Self> {
        fn each<const K: usize, T>(b: &[u8], f: impl Fn([u8; K]) -> T) -> Vec<T> {
            b.chunks_exact(K)
                .map(|c| f(c.try_into().expect("chunks_exact")))
                .collect()
        }
        Some(match kind {
            Type::U8 => Data::U8(bytes.to_vec()),
            Type::U32 => Data::U32(each(bytes, u32::from_le_bytes)),
            Type::U64 => Data::U64(each(bytes, u64::from_le_bytes)),
            Type::I32 => Data::I32(each(bytes, i32::from_le_bytes)),
            Type::F32 => Data::F32(each(bytes, f32::from_le_bytes)),
            Type::F64 => Data::F64(each(bytes, f64::from_le_bytes)),
            _ => return None,
        })
    }
}

/// One named chunk of a frame: `rows` x `columns` values, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    /// Its name (`particles/position`).
    pub name: String,
    /// Values per row (M in the specification).
    pub columns: u32,
    /// The values.
    pub data: Data,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Entry {
    frame: u64,
    rows: u64,
    location: u64,
    columns: u32,
    id: u16,
    kind: u8,
    flags: u8,
}

impl Entry {
    fn bytes(&self) -> [u8; 32] {
        let mut b = [0u8; 32];
        b[0..8].copy_from_slice(&self.frame.to_le_bytes());
        b[8..16].copy_from_slice(&self.rows.to_le_bytes());
        b[16..24].copy_from_slice(&self.location.to_le_bytes());
        b[24..28].copy_from_slice(&self.columns.to_le_bytes());
        b[28..30].copy_from_slice(&self.id.to_le_bytes());
        b[30] = self.kind;
        b[31] = self.flags;
        b
    }

    fn parse(b: &[u8]) -> Self {
        let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        Self {
            frame: u64_at(0),
            rows: u64_at(8),
            location: u64_at(16),
            columns: u32::from_le_bytes(b[24..28].try_into().expect("4 bytes")),
            id: u16::from_le_bytes([b[28], b[29]]),
            kind: b[30],
            flags: b[31],
        }
    }

    fn data_bytes(&self) -> Option<u64> {
        let size = Type::from_code(self.kind)?.size();
        self.rows
            .checked_mul(u64::from(self.columns))?
            .checked_mul(size)
    }
}

#[derive(Clone, Debug)]
struct Header {
    index_location: u64,
    index_entries: u64,
    namelist_location: u64,
    namelist_segments: u64,
    schema_version: u32,
    gsd_version: u32,
    application: String,
    schema: String,
}

fn fixed_text(s: &str) -> Result<[u8; 64]> {
    ensure!(
        s.len() < 64 && !s.contains('\0'),
        "GSD header text `{s}` must be under 64 bytes, without 0 bytes"
    );
    let mut b = [0u8; 64];
    b[..s.len()].copy_from_slice(s.as_bytes());
    Ok(b)
}

impl Header {
    fn bytes(&self) -> Result<[u8; 256]> {
        let mut b = [0u8; 256];
        b[0..8].copy_from_slice(&MAGIC.to_le_bytes());
        b[8..16].copy_from_slice(&self.index_location.to_le_bytes());
        b[16..24].copy_from_slice(&self.index_entries.to_le_bytes());
        b[24..32].copy_from_slice(&self.namelist_location.to_le_bytes());
        b[32..40].copy_from_slice(&self.namelist_segments.to_le_bytes());
        b[40..44].copy_from_slice(&self.schema_version.to_le_bytes());
        b[44..48].copy_from_slice(&self.gsd_version.to_le_bytes());
        b[48..112].copy_from_slice(&fixed_text(&self.application)?);
        b[112..176].copy_from_slice(&fixed_text(&self.schema)?);
        Ok(b)
    }

    fn parse(b: &[u8; 256]) -> Result<Self> {
        let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        let text = |r: std::ops::Range<usize>| {
            let s = &b[r];
            let end = s.iter().position(|&c| c == 0).unwrap_or(s.len());
            String::from_utf8_lossy(&s[..end]).into_owned()
        };
        ensure!(
            u64_at(0) == MAGIC,
            "not a GSD file (its magic number is wrong)"
        );
        let h = Self {
            index_location: u64_at(8),
            index_entries: u64_at(16),
            namelist_location: u64_at(24),
            namelist_segments: u64_at(32),
            schema_version: u32_at(40),
            gsd_version: u32_at(44),
            application: text(48..112),
            schema: text(112..176),
        };
        ensure!(
            h.gsd_version >> 16 == 2,
            "GSD file-layer version {}.{} is not supported (only 2.x is)",
            h.gsd_version >> 16,
            h.gsd_version & 0xffff
        );
        Ok(h)
    }
}

fn write_at(file: &mut File, at: u64, bytes: &[u8]) -> std::io::Result<()> {
    file.seek(SeekFrom::Start(at))?;
    file.write_all(bytes)
}

fn read_at(file: &mut File, at: u64, len: u64) -> std::io::Result<Vec<u8>> {
    let mut b = vec![0u8; len as usize];
    file.seek(SeekFrom::Start(at))?;
    file.read_exact(&mut b)?;
    Ok(b)
}

/// A GSD file opened for reading: its names and its index (whole frames only).
pub struct Reader {
    file: File,
    path: PathBuf,
    header: Header,
    names: Vec<String>,
    /// Index entries, sorted by frame and name id.
    entries: Vec<Entry>,
    /// Where each frame's entries start in `entries`, and one past the last.
    frame_starts: Vec<usize>,
}

impl Reader {
    /// Opens `path` and reads its index.
    pub fn open(path: &Path) -> Result<Self> {
        let ctx = || format!("reading the GSD file {}", path.display());
        let mut file = File::open(path).with_context(ctx)?;
        let size = file.metadata().with_context(ctx)?.len();
        ensure!(
            size >= HEADER_BYTES,
            "{} is not a GSD file: {size} bytes, shorter than the header",
            path.display()
        );
        let head: [u8; 256] = read_at(&mut file, 0, HEADER_BYTES)
            .with_context(ctx)?
            .try_into()
            .expect("256 bytes");
        let header = Header::parse(&head).with_context(ctx)?;
        let corrupt = |what: &str| anyhow!("{} is corrupt: {what}", path.display());
        let names_len = header
            .namelist_segments
            .checked_mul(NAME_SEGMENT)
            .filter(|&n| header.namelist_location.saturating_add(n) <= size)
            .ok_or_else(|| corrupt("its name list lies beyond its end"))?;
        let raw = read_at(&mut file, header.namelist_location, names_len).with_context(ctx)?;
        let names: Vec<String> = raw
            .split(|&c| c == 0)
            .take_while(|n| !n.is_empty())
            .map(|n| String::from_utf8_lossy(n).into_owned())
            .collect();
        let index_len = header
            .index_entries
            .checked_mul(ENTRY_BYTES)
            .filter(|&n| header.index_location.saturating_add(n) <= size)
            .ok_or_else(|| corrupt("its index lies beyond its end"))?;
        let raw = read_at(&mut file, header.index_location, index_len).with_context(ctx)?;
        let mut entries: Vec<Entry> = Vec::new();
        let mut frame_starts = Vec::new();
        for b in raw.chunks_exact(ENTRY_BYTES as usize) {
            let e = Entry::parse(b);
            if e.location == 0 {
                break;
            }
            let end = e.data_bytes().and_then(|n| e.location.checked_add(n));
            if end.is_none_or(|end| end > size) || usize::from(e.id) >= names.len() || e.flags != 0
            {
                return Err(corrupt(&format!(
                    "index entry {} (frame {}) is invalid",
                    entries.len(),
                    e.frame
                )));
            }
            match entries.last() {
                None if e.frame != 0 => return Err(corrupt("its first frame is not frame 0")),
                Some(p) if (e.frame, e.id) <= (p.frame, p.id) || e.frame > p.frame + 1 => {
                    return Err(corrupt("its index is not sorted by frame and name"));
                }
                _ => {}
            }
            if entries.last().is_none_or(|p| p.frame != e.frame) {
                frame_starts.push(entries.len());
            }
            entries.push(e);
        }
        frame_starts.push(entries.len());
        Ok(Self {
            file,
            path: path.to_path_buf(),
            header,
            names,
            entries,
            frame_starts,
        })
    }

    /// Number of frames.
    pub fn frames(&self) -> u64 {
        self.frame_starts.len() as u64 - 1
    }

    /// The schema's name and version (`0xaaaabbbb` is `aaaa.bbbb`).
    pub fn schema(&self) -> (&str, u32) {
        (&self.header.schema, self.header.schema_version)
    }

    /// The application that wrote the file.
    pub fn application(&self) -> &str {
        &self.header.application
    }

    /// Every chunk name of the file, in id order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    fn frame_entries(&self, frame: u64) -> &[Entry] {
        let k = frame as usize;
        match (self.frame_starts.get(k), self.frame_starts.get(k + 1)) {
            (Some(&a), Some(&b)) => &self.entries[a..b],
            _ => &[],
        }
    }

    /// The names of the chunks in `frame`.
    pub fn chunk_names(&self, frame: u64) -> Vec<&str> {
        self.frame_entries(frame)
            .iter()
            .map(|e| self.names[usize::from(e.id)].as_str())
            .collect()
    }

    /// The chunk `name` of `frame`, if the frame holds it.
    pub fn chunk(&mut self, frame: u64, name: &str) -> Result<Option<Chunk>> {
        let Some(id) = self.names.iter().position(|n| n == name) else {
            return Ok(None);
        };
        let Some(e) = self
            .frame_entries(frame)
            .iter()
            .find(|e| usize::from(e.id) == id)
            .copied()
        else {
            return Ok(None);
        };
        let kind = Type::from_code(e.kind).expect("validated on open");
        let bytes = read_at(
            &mut self.file,
            e.location,
            e.data_bytes().expect("validated"),
        )
        .with_context(|| format!("reading {} of {}", name, self.path.display()))?;
        let data = Data::from_le(kind, &bytes).ok_or_else(|| {
            anyhow!(
                "{}: chunk {name} has type {kind:?}, which this reader does not read",
                self.path.display()
            )
        })?;
        Ok(Some(Chunk {
            name: name.to_string(),
            columns: e.columns,
            data,
        }))
    }
}

/// A GSD file being written: frames are appended, each with a fixed set of chunk
/// names given when the file is created.
pub struct Writer {
    file: File,
    path: PathBuf,
    header: Header,
    names: Vec<String>,
    /// Entries in the index.
    used: u64,
    frames: u64,
    /// Where the next data goes: the end of the file.
    end: u64,
}

impl Writer {
    /// Creates `path` (replacing any file there) for chunks named `names`.
    pub fn create(
        path: &Path,
        application: &str,
        schema: (&str, u32),
        names: &[&str],
    ) -> Result<Self> {
        ensure!(
            !names.is_empty() && names.len() < usize::from(u16::MAX),
            "a GSD file needs from 1 to 65534 chunk names"
        );
        for n in names {
            ensure!(
                !n.is_empty() && !n.contains('\0'),
                "GSD chunk name `{n}` must be non-empty, without 0 bytes"
            );
        }
        let mut list: Vec<u8> = names.iter().flat_map(|n| n.bytes().chain([0])).collect();
        // A 0 byte after the last name ends the list.
        let segments = (list.len() as u64 + 1).div_ceil(NAME_SEGMENT);
        list.resize((segments * NAME_SEGMENT) as usize, 0);
        let header = Header {
            index_location: HEADER_BYTES,
            index_entries: INITIAL_ENTRIES,
            namelist_location: HEADER_BYTES + INITIAL_ENTRIES * ENTRY_BYTES,
            namelist_segments: segments,
            schema_version: schema.1,
            gsd_version: GSD_VERSION,
            application: application.to_string(),
            schema: schema.0.to_string(),
        };
        let mut bytes = header.bytes()?.to_vec();
        bytes.resize((HEADER_BYTES + INITIAL_ENTRIES * ENTRY_BYTES) as usize, 0);
        bytes.extend_from_slice(&list);
        let ctx = || format!("creating {}", path.display());
        // Readable too: growing the index copies it.
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .with_context(ctx)?;
        file.write_all(&bytes)
            .and_then(|()| file.sync_all())
            .with_context(ctx)?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
            header,
            names: names.iter().map(|n| n.to_string()).collect(),
            used: 0,
            frames: 0,
            end: bytes.len() as u64,
        })
    }

    /// Opens `path` to append after its first `keep` frames, dropping any frame
    /// after them; refuses a file with fewer frames, or other chunk names.
    pub fn reopen(path: &Path, keep: u64, names: &[&str]) -> Result<Self> {
        let reader = Reader::open(path)?;
        let d = path.display();
        ensure!(
            reader.names == names,
            "{d} holds the chunks {:?}, not the {:?} of this run",
            reader.names,
            names
        );
        ensure!(
            reader.frames() >= keep,
            "{d} holds {} frames, fewer than the {keep} that were written before the checkpoint: the trajectory is incomplete (--force restarts the run)",
            reader.frames()
        );
        let kept = reader.frame_starts[keep as usize];
        let header = reader.header.clone();
        let data_end = reader.entries[..kept]
            .iter()
            .map(|e| e.location + e.data_bytes().expect("validated"))
            .max()
            .unwrap_or(0);
        let end = data_end
            .max(header.index_location + header.index_entries * ENTRY_BYTES)
            .max(header.namelist_location + header.namelist_segments * NAME_SEGMENT);
        let dropped = (reader.entries.len() - kept) as u64;
        drop(reader);
        let ctx = || format!("truncating {} to {keep} frames", path.display());
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .with_context(ctx)?;
        // The index first: once its dropped entries are zeros, the file holds `keep`
        // frames whatever happens to the bytes after `end`.
        let at = header.index_location + kept as u64 * ENTRY_BYTES;
        write_at(&mut file, at, &vec![0u8; (dropped * ENTRY_BYTES) as usize])
            .and_then(|()| file.set_len(end))
            .and_then(|()| file.sync_all())
            .with_context(ctx)?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
            header,
            names: names.iter().map(|n| n.to_string()).collect(),
            used: kept as u64,
            frames: keep,
            end,
        })
    }

    /// Frames written.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Appends one frame holding `chunks` (each name at most once).
    pub fn write_frame(&mut self, chunks: &[Chunk]) -> Result<()> {
        let mut entries = Vec::with_capacity(chunks.len());
        let mut data = Vec::new();
        for c in chunks {
            let id = self
                .names
                .iter()
                .position(|n| *n == c.name)
                .ok_or_else(|| anyhow!("chunk {} is not among the file's names", c.name))?;
            let columns = u64::from(c.columns);
            ensure!(
                columns > 0 && (c.data.len() as u64).is_multiple_of(columns) && !c.data.is_empty(),
                "chunk {}: {} values do not fill rows of {columns}",
                c.name,
                c.data.len()
            );
            entries.push((id, c));
        }
        // The index is sorted by name id within a frame.
        entries.sort_by_key(|&(id, _)| id);
        ensure!(
            entries.windows(2).all(|w| w[0].0 != w[1].0),
            "a frame holds each chunk once"
        );
        let mut index = Vec::with_capacity(entries.len() * ENTRY_BYTES as usize);
        for &(id, c) in &entries {
            let e = Entry {
                frame: self.frames,
                rows: c.data.len() as u64 / u64::from(c.columns),
                location: self.end + data.len() as u64,
                columns: c.columns,
                id: id as u16,
                kind: c.data.kind() as u8,
                flags: 0,
            };
            index.extend_from_slice(&e.bytes());
            c.data.append_le(&mut data);
        }
        let what = format!("writing frame {} of {}", self.frames, self.path.display());
        let ctx = || what.clone();
        write_at(&mut self.file, self.end, &data).with_context(ctx)?;
        self.end += data.len() as u64;
        let count = entries.len() as u64;
        if self.used + count > self.header.index_entries {
            self.grow_index(self.used + count).with_context(ctx)?;
        }
        // Last: the frame exists once its entries do.
        let at = self.header.index_location + self.used * ENTRY_BYTES;
        write_at(&mut self.file, at, &index).with_context(ctx)?;
        self.used += count;
        self.frames += 1;
        Ok(())
    }

    /// Moves the index to a block at the end of the file with room for `needed`
    /// entries (doubling), then points the header at it.
    fn grow_index(&mut self, needed: u64) -> std::io::Result<()> {
        let mut entries = self.header.index_entries.max(1);
        while entries < needed {
            entries *= 2;
        }
        let mut block = read_at(
            &mut self.file,
            self.header.index_location,
            self.used * ENTRY_BYTES,
        )?;
        block.resize((entries * ENTRY_BYTES) as usize, 0);
        let at = self.end;
        write_at(&mut self.file, at, &block)?;
        // The copy is on disk before the header names it.
        self.file.sync_data()?;
        self.header.index_location = at;
        self.header.index_entries = entries;
        self.end += block.len() as u64;
        let head = self.header.bytes().map_err(std::io::Error::other)?;
        write_at(&mut self.file, 0, &head)
    }

    /// Flushes everything written to disk (before a checkpoint counts the frames).
    pub fn sync(&self) -> Result<()> {
        self.file
            .sync_data()
            .with_context(|| format!("flushing {}", self.path.display()))
    }
}

/// One frame of a HOOMD-schema file as this crate writes it: a 2D box, positions
/// and images, and per-particle logged fields.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// `configuration/step`.
    pub step: u64,
    /// `configuration/box`: Lx, Ly, Lz, xy, xz, yz.
    pub box_: [f32; 6],
    /// `configuration/dimensions`.
    pub dimensions: u8,
    /// `particles/position`, in the box centred on the origin.
    pub position: Vec<[f32; 3]>,
    /// `particles/image`: the unwrapped position is `position + image * L`.
    pub image: Vec<[i32; 3]>,
    /// The `log/...` chunks, by name without `log/` (`particles/area`), one value
    /// per particle.
    pub log: BTreeMap<String, Data>,
}

/// The names of the chunks [`Frame::chunks`] writes, with `log` fields named `logged`.
pub fn frame_names(logged: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = [
        "configuration/step",
        "configuration/dimensions",
        "configuration/box",
        "particles/N",
        "particles/position",
        "particles/image",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.extend(logged.iter().map(|l| format!("log/{l}")));
    v
}

impl Frame {
    /// The frame's chunks, every one in every frame (a reader then never falls back
    /// to frame 0's values).
    pub fn chunks(&self) -> Vec<Chunk> {
        let chunk = |name: &str, columns, data| Chunk {
            name: name.to_string(),
            columns,
            data,
        };
        let mut v = vec![
            chunk("configuration/step", 1, Data::U64(vec![self.step])),
            chunk(
                "configuration/dimensions",
                1,
                Data::U8(vec![self.dimensions]),
            ),
            chunk("configuration/box", 1, Data::F32(self.box_.to_vec())),
            chunk(
                "particles/N",
                1,
                Data::U32(vec![self.position.len() as u32]),
            ),
            chunk(
                "particles/position",
                3,
                Data::F32(self.position.iter().flatten().copied().collect()),
            ),
            chunk(
                "particles/image",
                3,
                Data::I32(self.image.iter().flatten().copied().collect()),
            ),
        ];
        for (name, data) in &self.log {
            v.push(chunk(&format!("log/{name}"), 1, data.clone()));
        }
        v
    }
}

impl Reader {
    /// Frame `k` of a HOOMD-schema file written by this crate (every chunk in
    /// every frame; positions and images as N x 3).
    pub fn frame(&mut self, k: u64) -> Result<Frame> {
        let d = self.path.display().to_string();
        ensure!(
            k < self.frames(),
            "{d} has {} frames: there is no frame {k}",
            self.frames()
        );
        ensure!(
            self.header.schema == HOOMD_SCHEMA.0,
            "{d} is not a HOOMD-schema GSD file (its schema is `{}`)",
            self.header.schema
        );
        let mut need = |name: &str| -> Result<Chunk> {
            self.chunk(k, name)?
                .ok_or_else(|| anyhow!("{d}: frame {k} has no {name}"))
        };
        let step = match need("configuration/step")?.data {
            Data::U64(v) if v.len() == 1 => v[0],
            _ => bail!("{d}: frame {k}: configuration/step is not one uint64"),
        };
        let dimensions = match need("configuration/dimensions")?.data {
            Data::U8(v) if v.len() == 1 => v[0],
            _ => bail!("{d}: frame {k}: configuration/dimensions is not one uint8"),
        };
        let box_: [f32; 6] = match need("configuration/box")?.data {
            Data::F32(v) if v.len() == 6 => v.try_into().expect("6 values"),
            _ => bail!("{d}: frame {k}: configuration/box is not 6 float32"),
        };
        let n = match need("particles/N")?.data {
            Data::U32(v) if v.len() == 1 => v[0] as usize,
            _ => bail!("{d}: frame {k}: particles/N is not one uint32"),
        };
        let position: Vec<[f32; 3]> = match need("particles/position")? {
            Chunk {
                columns: 3,
                data: Data::F32(v),
                ..
            } if v.len() == 3 * n => v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            _ => bail!("{d}: frame {k}: particles/position is not N x 3 float32"),
        };
        let image: Vec<[i32; 3]> = match need("particles/image")? {
            Chunk {
                columns: 3,
                data: Data::I32(v),
                ..
            } if v.len() == 3 * n => v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            _ => bail!("{d}: frame {k}: particles/image is not N x 3 int32"),
        };
        let mut log = BTreeMap::new();
        let logged: Vec<String> = self
            .chunk_names(k)
            .iter()
            .filter_map(|n| n.strip_prefix("log/").map(String::from))
            .collect();
        for name in logged {
            let c = self.chunk(k, &format!("log/{name}"))?.expect("listed");
            log.insert(name, c.data);
        }
        Ok(Frame {
            step,
            box_,
            dimensions,
            position,
            image,
            log,
        })
    }
}

/// Frame `k` of the HOOMD-schema GSD file at `path` (see [`Reader::frame`]).
pub fn read_frame(path: &Path, k: u64) -> Result<Frame> {
    Reader::open(path)?.frame(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("confluent-gsd-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    fn frame(k: u64, n: usize) -> Frame {
        let mut log = BTreeMap::new();
        log.insert(
            "particles/area".to_string(),
            Data::F64(
                (0..n)
                    .map(|i| 1.0 + 1e-12 * (i as f64) + k as f64)
                    .collect(),
            ),
        );
        log.insert(
            "particles/cluster".to_string(),
            Data::I32((0..n).map(|i| i as i32 - k as i32).collect()),
        );
        Frame {
            step: 100 * k,
            box_: [4.0, 4.0, 1.0, 0.0, 0.0, 0.0],
            dimensions: 2,
            position: (0..n)
                .map(|i| [i as f32 * 0.1 - 2.0, k as f32 * 0.01, 0.0])
                .collect(),
            image: (0..n).map(|i| [i as i32, -(k as i32), 0]).collect(),
            log,
        }
    }

    fn names() -> Vec<String> {
        frame_names(&["particles/area", "particles/cluster"])
    }

    fn create(path: &Path) -> Writer {
        let n = names();
        let n: Vec<&str> = n.iter().map(String::as_str).collect();
        Writer::create(path, "confluent test", HOOMD_SCHEMA, &n).unwrap()
    }

    #[test]
    fn frames_round_trip_through_index_growth() {
        let p = tmp("round.gsd");
        let mut w = create(&p);
        // 8 chunks a frame: the 128 initial entries fill at frame 16, and again at 32.
        for k in 0..40 {
            w.write_frame(&frame(k, 7).chunks()).unwrap();
        }
        let mut r = Reader::open(&p).unwrap();
        assert_eq!(r.frames(), 40);
        assert_eq!(r.schema(), HOOMD_SCHEMA);
        assert_eq!(r.application(), "confluent test");
        for k in [0, 15, 16, 39] {
            assert_eq!(r.frame(k).unwrap(), frame(k, 7), "frame {k}");
        }
        let e = r.frame(40).unwrap_err().to_string();
        assert!(e.contains("40 frames: there is no frame 40"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }

    /// A process killed while writing a frame leaves its data without index
    /// entries: the file reads as the frames before it, and reopening it appends
    /// after them.
    #[test]
    fn a_cut_frame_is_not_in_the_file_and_reopening_drops_frames() {
        let p = tmp("cut.gsd");
        let mut w = create(&p);
        for k in 0..20 {
            w.write_frame(&frame(k, 5).chunks()).unwrap();
        }
        // What a kill between the data and the index leaves: data past the end.
        let end = w.end;
        write_at(&mut w.file, end, &[7u8; 300]).unwrap();
        drop(w);
        assert_eq!(Reader::open(&p).unwrap().frames(), 20);
        let n = names();
        let n: Vec<&str> = n.iter().map(String::as_str).collect();
        // Keep 12 (the index moved past frame 16's data: that stays, unreferenced).
        let mut w = Writer::reopen(&p, 12, &n).unwrap();
        for k in 12..25 {
            w.write_frame(&frame(k, 5).chunks()).unwrap();
        }
        let mut r = Reader::open(&p).unwrap();
        assert_eq!(r.frames(), 25);
        for k in 0..25 {
            assert_eq!(r.frame(k).unwrap(), frame(k, 5), "frame {k}");
        }
        // Keep everything, then nothing.
        drop(Writer::reopen(&p, 25, &n).unwrap());
        assert_eq!(Reader::open(&p).unwrap().frames(), 25);
        let mut w = Writer::reopen(&p, 0, &n).unwrap();
        assert_eq!(Reader::open(&p).unwrap().frames(), 0);
        w.write_frame(&frame(3, 5).chunks()).unwrap();
        assert_eq!(Reader::open(&p).unwrap().frame(0).unwrap(), frame(3, 5));
        // Refused: more frames than the file holds, other names.
        let e = Writer::reopen(&p, 2, &n).err().unwrap().to_string();
        assert!(e.contains("holds 1 frames, fewer than the 2"), "{e}");
        let e = Writer::reopen(&p, 0, &n[..3]).err().unwrap().to_string();
        assert!(e.contains("not the"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn bad_files_are_refused_with_a_reason() {
        let p = tmp("bad.gsd");
        std::fs::write(&p, b"short").unwrap();
        let e = Reader::open(&p).err().unwrap().to_string();
        assert!(e.contains("shorter than the header"), "{e}");
        std::fs::write(&p, [0u8; 300]).unwrap();
        let e = format!("{:#}", Reader::open(&p).err().unwrap());
        assert!(e.contains("magic number"), "{e}");
        let mut w = create(&p);
        w.write_frame(&frame(0, 3).chunks()).unwrap();
        drop(w);
        // An index entry pointing past the end.
        let len = std::fs::metadata(&p).unwrap().len();
        std::fs::OpenOptions::new()
            .write(true)
            .open(&p)
            .unwrap()
            .set_len(len - 4)
            .unwrap();
        let e = Reader::open(&p).err().unwrap().to_string();
        assert!(e.contains("corrupt") && e.contains("invalid"), "{e}");
        let mut w = create(&p);
        let mut c = frame(0, 3).chunks();
        c[4].columns = 2;
        let e = w.write_frame(&c).unwrap_err().to_string();
        assert!(e.contains("do not fill rows of 2"), "{e}");
        c[4].name = "nope".into();
        let e = w.write_frame(&c).unwrap_err().to_string();
        assert!(e.contains("not among the file's names"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }
}
