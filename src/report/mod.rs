//! Machine-readable records (CSV, JSONL, TOML written atomically) and plots of runs.

pub mod plot;
pub mod stats;

use crate::error::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary file and a rename, so a reader (or a crash) never
/// sees half a file. The temporary file is this process's own, so processes writing the same path
/// at once (the tasks of a Slurm array) do not write into each other's.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// [`write_atomic`] with the contents written by `write` into the temporary file: where `write`
/// (or the disk) fails, the temporary file is removed and `path` keeps its previous contents.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let written = File::create(&tmp).and_then(|mut f| {
        write(&mut f)?;
        f.sync_data()
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(format!("writing {}", path.display()), e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(
            format!("renaming {} to {}", tmp.display(), path.display()),
            e,
        )
    })
}

/// Creates a directory and its parents, with a clear error.
pub fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path)
        .map_err(|e| Error::io(format!("creating directory {}", path.display()), e))
}

/// A CSV file with a fixed header, appended to and flushed row by row (a crash loses at most the
/// row being written).
pub struct CsvWriter {
    path: PathBuf,
    out: BufWriter<File>,
    columns: usize,
}

impl CsvWriter {
    /// Creates `path` with `header`, or, with `append`, continues an existing file whose header
    /// must match or be a prefix of `header` (a file of an older version: its rows get the new
    /// columns, empty).
    pub fn open(path: &Path, header: &[&str], append: bool) -> Result<Self> {
        let exists = append && path.exists();
        if exists {
            let text = std::fs::read_to_string(path)
                .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
            let first = text.lines().next().unwrap_or("");
            let want = header.join(",");
            if first != want {
                // Newer versions only append columns: an older file gets them, empty.
                let old: Vec<&str> = first.split(',').collect();
                if old.len() >= header.len() || old[..] != header[..old.len()] {
                    return Err(Error::config(format!(
                        "{} has header `{first}`, expected `{want}`: it was written by another version of grove",
                        path.display()
                    )));
                }
                let pad = ",".repeat(header.len() - old.len());
                let mut upgraded = format!("{want}\n");
                for line in text.lines().skip(1) {
                    upgraded.push_str(line);
                    upgraded.push_str(&pad);
                    upgraded.push('\n');
                }
                write_atomic(path, upgraded.as_bytes())?;
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(exists)
            .write(true)
            .truncate(!exists)
            .open(path)
            .map_err(|e| Error::io(format!("opening {}", path.display()), e))?;
        let mut w = CsvWriter {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
            columns: header.len(),
        };
        if !exists {
            w.write_line(&header.join(","))?;
        }
        Ok(w)
    }

    /// Appends one row (already formatted fields) and flushes.
    pub fn row(&mut self, fields: &[String]) -> Result<()> {
        debug_assert_eq!(fields.len(), self.columns);
        self.write_line(&fields.join(","))
    }

    fn write_line(&mut self, line: &str) -> Result<()> {
        writeln!(self.out, "{line}")
            .and_then(|_| self.out.flush())
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))
    }
}

/// Keeps the header and the first `rows` data rows of a CSV file (resuming from a checkpoint).
pub fn truncate_csv(path: &Path, rows: usize) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let kept: Vec<&str> = text.lines().take(rows + 1).collect();
    write_atomic(path, format!("{}\n", kept.join("\n")).as_bytes())
}

/// A JSON-lines file, one serde value per line (buffered: [`JsonlWriter::flush`] writes the
/// lines out).
pub struct JsonlWriter {
    path: PathBuf,
    out: BufWriter<File>,
    /// Lines written through this writer (a resumed run sets it to the file's line count, so it
    /// counts the file's lines).
    pub lines: u64,
}

impl JsonlWriter {
    /// Opens `path` for writing, appended to (`append`) or truncated; creates the file if needed.
    pub fn open(path: &Path, append: bool) -> Result<Self> {
        let file = OpenOptions::new()
            .create(true)
            .append(append)
            .write(true)
            .truncate(!append)
            .open(path)
            .map_err(|e| Error::io(format!("opening {}", path.display()), e))?;
        Ok(JsonlWriter {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
            lines: 0,
        })
    }

    /// Writes `value` as one JSON line (buffered; [`JsonlWriter::flush`] writes it out).
    pub fn write<T: serde::Serialize>(&mut self, value: &T) -> Result<()> {
        let line = serde_json::to_string(value)
            .map_err(|e| Error::config(format!("serializing a record: {e}")))?;
        self.lines += 1;
        writeln!(self.out, "{line}")
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))
    }

    /// Writes the buffered lines to the file.
    pub fn flush(&mut self) -> Result<()> {
        self.out
            .flush()
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))
    }
}

/// Reads a CSV file written by [`CsvWriter`] into its header and rows of fields.
pub fn read_csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<String>>)> {
    let text = read_record(path)?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    Ok((header, rows))
}

/// The packed twin of a record file: `episodes.csv` -> `episodes.csv.gz`.
pub fn packed_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(".gz");
    name.into()
}

/// Whether the record file `path` exists, as itself or packed ([`packed_path`]).
pub fn record_exists(path: &Path) -> bool {
    path.is_file() || packed_path(path).is_file()
}

/// The text of record file `path`, or of its packed twin (gzip, [`pack_record`]) where `path`
/// itself is absent: committed records are kept packed, and every reader reads them through here.
pub fn read_record(path: &Path) -> Result<String> {
    if path.is_file() || !packed_path(path).is_file() {
        return std::fs::read_to_string(path)
            .map_err(|e| Error::io(format!("reading {}", path.display()), e));
    }
    let gz = packed_path(path);
    String::from_utf8(unpack(&gz)?).map_err(|e| {
        Error::io(
            format!("unpacking {}", gz.display()),
            std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        )
    })
}

/// The bytes a gzip file `gz` unpacks to.
fn unpack(gz: &Path) -> Result<Vec<u8>> {
    use std::io::Read as _;
    let file =
        std::fs::File::open(gz).map_err(|e| Error::io(format!("reading {}", gz.display()), e))?;
    let mut bytes = vec![];
    flate2::read::GzDecoder::new(file)
        .read_to_end(&mut bytes)
        .map_err(|e| {
            Error::io(
                format!(
                    "unpacking {} (a gzip file; `gzip -t` checks it)",
                    gz.display()
                ),
                e,
            )
        })?;
    Ok(bytes)
}

/// Packs record file `path` into its gzip twin ([`packed_path`]; best compression, no name or
/// time in the header, so the same text packs to the same bytes) and removes `path`; `false` if
/// `path` does not exist. The twin is written atomically, then checked to unpack to the same
/// text before `path` goes.
pub fn pack_record(path: &Path) -> Result<bool> {
    use std::io::Write as _;
    if !path.is_file() {
        return Ok(false);
    }
    let text =
        std::fs::read(path).map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let mut enc = flate2::GzBuilder::new()
        .mtime(0)
        .write(Vec::new(), flate2::Compression::best());
    enc.write_all(&text)
        .and_then(|()| enc.try_finish())
        .map_err(|e| Error::io(format!("packing {}", path.display()), e))?;
    let gz = packed_path(path);
    write_atomic(&gz, &enc.get_ref()[..])?;
    if unpack(&gz)? != text {
        return Err(Error::config(format!(
            "{} does not unpack to {}: the original is kept",
            gz.display(),
            path.display()
        )));
    }
    std::fs::remove_file(path).map_err(|e| Error::io(format!("removing {}", path.display()), e))?;
    Ok(true)
}

/// The process's resident memory now, in bytes (`VmRSS` of `/proc/self/status`; 0 where there is
/// none, as off Linux).
pub fn resident_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            Some(kib * 1024)
        })
        .unwrap_or(0)
}

/// The machine: CPU model and cores (from `/proc/cpuinfo` where there is one).
pub fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map_or("unknown CPU".to_string(), |m| m.trim().to_string());
    let logical = info.lines().filter(|l| l.starts_with("processor")).count();
    let flags = info
        .lines()
        .find(|l| l.starts_with("flags"))
        .map(|l| {
            ["avx2", "avx512f", "fma"]
                .into_iter()
                .filter(|f| l.split_whitespace().any(|w| w == *f))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default();
    let mut s = format!("{cores} cores available to grove");
    if logical > 0 {
        s.push_str(&format!(" ({logical} logical CPUs in /proc/cpuinfo)"));
    }
    s.push_str(&format!(", {model}"));
    if !flags.is_empty() {
        s.push_str(&format!(" ({flags})"));
    }
    s.push_str(&format!(
        ", {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    ));
    s
}

/// JSON for f32 fields that may be infinite or NaN (JSON numbers cannot be): finite values as
/// numbers, the others as the strings `"inf"`, `"-inf"` and `"NaN"`; `null` (what serde_json
/// wrote for them before) reads as NaN. For `#[serde(with = "crate::report::json_f32")]`.
pub mod json_f32 {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes `x` as a number, or as `"inf"`, `"-inf"` or `"NaN"`.
    pub fn serialize<S: Serializer>(x: &f32, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f32(*x)
        } else if x.is_nan() {
            s.serialize_str("NaN")
        } else if *x > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Num(f32),
        Text(String),
        Null(()),
    }

    /// Reads what [`serialize`] writes (and `null` as NaN).
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
        match Repr::deserialize(d)? {
            Repr::Num(x) => Ok(x),
            Repr::Null(()) => Ok(f32::NAN),
            Repr::Text(t) => match t.as_str() {
                "inf" => Ok(f32::INFINITY),
                "-inf" => Ok(f32::NEG_INFINITY),
                "NaN" => Ok(f32::NAN),
                other => Err(serde::de::Error::custom(format!(
                    "`{other}` is not a number (expected a number, \"inf\", \"-inf\" or \"NaN\")"
                ))),
            },
        }
    }

    #[cfg(test)]
    mod tests {
        #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
        struct S {
            #[serde(with = "super")]
            x: f32,
        }

        #[test]
        fn every_f32_goes_through_json_and_back() {
            for x in [0.0, -1.5, 3.4e38, f32::INFINITY, f32::NEG_INFINITY] {
                let text = serde_json::to_string(&S { x }).unwrap();
                assert_eq!(serde_json::from_str::<S>(&text).unwrap(), S { x }, "{text}");
            }
            let nan: S =
                serde_json::from_str(&serde_json::to_string(&S { x: f32::NAN }).unwrap()).unwrap();
            assert!(nan.x.is_nan());
            assert!(
                serde_json::from_str::<S>("{\"x\": null}")
                    .unwrap()
                    .x
                    .is_nan()
            );
        }
    }
}
