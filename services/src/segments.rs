//! The logger's output: a run directory's log as numbered segments (`log.csv`, `log-2.csv`, …;
//! names from `fuzzyloop_engine::log_segment_name`, joined by `read_run_log`). A new segment
//! starts when the current one reaches `logging.rotate_size` bytes or is
//! `logging.rotate_interval` old, always between two rows and with its own header, so no row
//! is lost, split or written twice at a boundary. Segments are created with `create_new`: an
//! existing one is never overwritten, and a logger (re)started in a run directory that has
//! segments starts after the last of them. docs/log-format.md, "Segments".

use crate::mcap_log::McapSegment;
use anyhow::{Context, Result};
use fuzzyloop_engine::{log_segment_name, log_segment_number, log_segments, LogRow};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Counts the bytes written through it (the size of the current segment, buffered or not).
pub struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// When to start a new segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation {
    /// Bytes per segment (0 = no limit).
    pub size: u64,
    /// Age of a segment [ns] (0 = no limit).
    pub interval_ns: u64,
}

impl Rotation {
    /// From `logging.rotate_size` and `logging.rotate_interval` (validated by crates/config).
    pub fn from_config(l: &fuzzyloop_config::LoggingConfig) -> Self {
        Self {
            size: l.rotate_size,
            interval_ns: fuzzyloop_engine::span_ns(l.rotate_interval),
        }
    }
}

/// The log of one logger process: the segment being written and those it wrote before.
pub struct SegmentWriter {
    dir: PathBuf,
    header: String,
    rotation: Rotation,
    number: u32,
    path: PathBuf,
    w: Counting<BufWriter<File>>,
    opened_ns: u64,
    rows_before: u64,
    rows_here: u64,
    written: Vec<PathBuf>,
    mcap: Option<McapOut>,
}

/// The MCAP files beside the segments (`logging.format = "both"`): one per segment, rotated
/// with it.
struct McapOut {
    instance: String,
    dof: usize,
    current: Option<McapSegment>,
    written: Vec<PathBuf>,
    rows_before: u64,
}

/// How the log ended ([`SegmentWriter::close`]).
pub struct Closed {
    /// Complete rows over all segments of this process.
    pub rows: u64,
    /// The segments this process wrote, in order.
    pub segments: Vec<PathBuf>,
    /// What went wrong while closing (flush, truncation, fsync).
    pub error: Option<String>,
    /// The MCAP files this process wrote, in order (empty without MCAP).
    pub mcap_segments: Vec<PathBuf>,
    /// Rows whose messages are in the MCAP files (None without MCAP); equal to `rows` unless
    /// a write failed (the MCAP is cut back to its last whole chunk).
    pub mcap_rows: Option<u64>,
}

/// The number of the first segment a logger starting in `dir` writes: one after the last
/// existing segment (gaps are never filled, so the order of segments is the order of time).
fn next_number(dir: &Path) -> Result<u32> {
    let existing = log_segments(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    let last = existing
        .iter()
        .filter_map(|p| log_segment_number(p.file_name()?.to_str()?))
        .max();
    Ok(last.map_or(1, |n| n + 1))
}

/// Create segment `number` (or the next free one after it) with `create_new`.
fn create(dir: &Path, mut number: u32) -> Result<(u32, PathBuf, File)> {
    loop {
        let path = dir.join(log_segment_name(number));
        match std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(f) => return Ok((number, path, f)),
            // Another logger of the same run directory got there first: take the next.
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && number < u32::MAX => {
                number += 1
            }
            Err(e) => return Err(e).with_context(|| format!("cannot create {}", path.display())),
        }
    }
}

impl SegmentWriter {
    /// Start the first segment of this process in `dir` and write its header.
    pub fn open(dir: &Path, header: &str, rotation: Rotation) -> Result<Self> {
        let (number, path, file) = create(dir, next_number(dir)?)?;
        let mut s = Self {
            dir: dir.to_path_buf(),
            header: header.to_string(),
            rotation,
            number,
            written: vec![path.clone()],
            path,
            w: Counting {
                inner: BufWriter::with_capacity(1 << 16, file),
                bytes: 0,
            },
            opened_ns: fuzzyloop_rt::now_ns(),
            rows_before: 0,
            rows_here: 0,
            mcap: None,
        };
        writeln!(s.w, "{}", s.header)
            .with_context(|| format!("writing the header of {}", s.path.display()))?;
        Ok(s)
    }

    /// Also write each segment as MCAP (`log.mcap` beside `log.csv`, …) for an instance with
    /// `dof` joints; [`Self::mcap_row`] adds a row's messages.
    pub fn with_mcap(mut self, instance: &str, dof: usize) -> Result<Self> {
        let seg = McapSegment::create(&self.path, instance, dof).with_context(|| {
            format!(
                "cannot create {}",
                crate::mcap_log::mcap_path(&self.path).display()
            )
        })?;
        self.mcap = Some(McapOut {
            instance: instance.into(),
            dof,
            written: vec![seg.path().to_path_buf()],
            current: Some(seg),
            rows_before: 0,
        });
        Ok(self)
    }

    /// Add `row`'s messages to the current MCAP (no-op without MCAP); call it right after
    /// [`Self::row`] wrote the row's CSV line, so both land in the same segment number.
    pub fn mcap_row<const N: usize>(&mut self, row: &LogRow<N>) -> std::io::Result<()> {
        match self.mcap.as_mut().and_then(|m| m.current.as_mut()) {
            Some(seg) => seg.row(row),
            None => Ok(()),
        }
    }

    /// The segment being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows written so far, over all segments of this process.
    pub fn rows(&self) -> u64 {
        self.rows_before + self.rows_here
    }

    fn due(&self, now_ns: u64) -> bool {
        // The larger of the two files of the segment decides.
        let mcap = self
            .mcap
            .as_ref()
            .and_then(|m| m.current.as_ref())
            .map_or(0, |m| m.bytes());
        (self.rotation.size != 0 && self.w.bytes.max(mcap) >= self.rotation.size)
            || (self.rotation.interval_ns != 0
                && now_ns.saturating_sub(self.opened_ns) >= self.rotation.interval_ns)
    }

    /// Close the current segment (flush, fsync) and start the next with its header.
    fn rotate(&mut self, now_ns: u64) -> std::io::Result<()> {
        self.w.flush()?;
        self.w.inner.get_ref().sync_all()?;
        if let Some(m) = self.mcap.as_mut() {
            if let Some(seg) = m.current.take() {
                let (rows, err) = seg.close(false);
                m.rows_before += rows;
                if let Some(e) = err {
                    return Err(std::io::Error::other(e));
                }
            }
        }
        let (number, path, file) = create(&self.dir, self.number.saturating_add(1))
            .map_err(|e| std::io::Error::other(format!("{e:#}")))?;
        if let Some(m) = self.mcap.as_mut() {
            let seg = McapSegment::create(&path, &m.instance, m.dof)?;
            m.written.push(seg.path().to_path_buf());
            m.current = Some(seg);
        }
        self.number = number;
        self.path = path.clone();
        self.written.push(path);
        self.w = Counting {
            inner: BufWriter::with_capacity(1 << 16, file),
            bytes: 0,
        };
        self.opened_ns = now_ns;
        self.rows_before += self.rows_here;
        self.rows_here = 0;
        writeln!(self.w, "{}", self.header)
    }

    /// Write one row with `f` (which writes it and its newline), starting a new segment first
    /// when the current one is due.
    pub fn row(
        &mut self,
        f: impl FnOnce(&mut Counting<BufWriter<File>>) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        if self.rotation
            != (Rotation {
                size: 0,
                interval_ns: 0,
            })
        {
            let now = fuzzyloop_rt::now_ns();
            if self.rows_here > 0 && self.due(now) {
                self.rotate(now)?;
            }
        }
        f(&mut self.w)?;
        self.rows_here += 1;
        Ok(())
    }

    /// Flush and fsync. After a write error (`failed`: a full disk, say) what is still
    /// buffered is dropped and the current segment is cut back to its last complete row, so a
    /// log never ends in half a line; the row count is then that of the file.
    pub fn close(self, failed: bool) -> Closed {
        let path = self.path.display().to_string();
        let mut inner = self.w.inner;
        let mut error = None;
        let mut cut = failed;
        if !failed {
            if let Err(e) = inner.flush() {
                error = Some(format!("flushing {path} failed: {e}"));
                cut = true;
            }
        }
        // What is still buffered after a failure may be half a row: dropped, never written.
        let (file, _unwritten) = inner.into_parts();
        let mut rows_here = self.rows_here;
        if cut {
            match truncate_to_last_row(&file) {
                Ok(complete) => rows_here = complete,
                Err(e) => {
                    error = Some(format!(
                        "{}cutting {path} back to whole rows failed: {e}",
                        error.map(|e| e + "; ").unwrap_or_default()
                    ))
                }
            }
        }
        if let Err(e) = file.sync_all() {
            error.get_or_insert(format!("fsync of {path} failed: {e}"));
        }
        let (mcap_segments, mcap_rows) = match self.mcap {
            Some(mut m) => {
                if let Some(seg) = m.current.take() {
                    let (rows, e) = seg.close(failed);
                    m.rows_before += rows;
                    if let Some(e) = e {
                        error = Some(error.map(|x| x + "; ").unwrap_or_default() + &e);
                    }
                }
                (m.written, Some(m.rows_before))
            }
            None => (Vec::new(), None),
        };
        Closed {
            rows: self.rows_before + rows_here,
            segments: self.written,
            error,
            mcap_segments,
            mcap_rows,
        }
    }
}

/// Cut `file` back to just after its last newline; returns the number of complete data rows
/// (lines after the header). Reads backwards in 64 KiB steps, so a large log costs little.
pub(crate) fn truncate_to_last_row(file: &File) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = file;
    let len = f.metadata()?.len();
    let mut end = len;
    let mut keep = 0u64;
    let mut buf = vec![0u8; 1 << 16];
    while end > 0 {
        let start = end.saturating_sub(buf.len() as u64);
        let n = (end - start) as usize;
        f.seek(SeekFrom::Start(start))?;
        f.read_exact(&mut buf[..n])?;
        if let Some(i) = buf[..n].iter().rposition(|&b| b == b'\n') {
            keep = start + i as u64 + 1;
            break;
        }
        end = start;
    }
    file.set_len(keep)?;
    f.seek(SeekFrom::Start(0))?;
    let mut lines = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        lines += buf[..n].iter().filter(|&&b| b == b'\n').count() as u64;
    }
    Ok(lines.saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fuzzyloop-seg-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Rotation by size: every segment starts with the header, rows are whole and in order,
    /// none lost or doubled; a second writer in the same directory starts after the last
    /// segment and leaves the earlier ones untouched.
    #[test]
    fn rotation_keeps_every_row_once_and_never_overwrites() {
        let dir = scratch("rot");
        let rot = Rotation {
            size: 4096,
            interval_ns: 0,
        };
        let mut w = SegmentWriter::open(&dir, "k,v", rot).unwrap();
        for k in 0..2000u64 {
            w.row(|w| writeln!(w, "{k},{}", k * 7)).unwrap();
        }
        let c = w.close(false);
        assert!(c.error.is_none());
        assert_eq!(c.rows, 2000);
        assert!(c.segments.len() > 3, "{:?}", c.segments);
        let before: Vec<Vec<u8>> = c
            .segments
            .iter()
            .map(|p| std::fs::read(p).unwrap())
            .collect();
        let mut ks = Vec::new();
        for (p, bytes) in c.segments.iter().zip(&before) {
            let text = std::str::from_utf8(bytes).unwrap();
            let mut lines = text.lines();
            assert_eq!(lines.next(), Some("k,v"), "{}", p.display());
            // Rotation happens once a segment reached the size: at most one row beyond it.
            assert!(
                bytes.len() < 4096 + 32,
                "{} is {} bytes",
                p.display(),
                bytes.len()
            );
            ks.extend(lines.map(|l| l.split(',').next().unwrap().parse::<u64>().unwrap()));
        }
        assert_eq!(ks, (0..2000).collect::<Vec<_>>());

        let w2 = SegmentWriter::open(&dir, "k,v", rot).unwrap();
        let expected = dir.join(log_segment_name(c.segments.len() as u32 + 1));
        assert_eq!(w2.path(), expected);
        drop(w2.close(false));
        for (p, bytes) in c.segments.iter().zip(&before) {
            assert_eq!(&std::fs::read(p).unwrap(), bytes, "{} changed", p.display());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A failed write leaves the segment cut back to its last whole row.
    #[test]
    fn close_after_failure_cuts_to_whole_rows() {
        let dir = scratch("cut");
        let mut w = SegmentWriter::open(
            &dir,
            "k,v",
            Rotation {
                size: 0,
                interval_ns: 0,
            },
        )
        .unwrap();
        w.row(|w| writeln!(w, "0,0")).unwrap();
        w.row(|w| writeln!(w, "1,7")).unwrap();
        w.w.flush().unwrap();
        // Half a row reaches the file, then the "disk is full".
        write!(w.w, "2,1").unwrap();
        w.w.flush().unwrap();
        let path = w.path().to_path_buf();
        let c = w.close(true);
        assert_eq!(c.rows, 2);
        assert_eq!(std::fs::read_to_string(path).unwrap(), "k,v\n0,0\n1,7\n");
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn row(k: u64) -> LogRow<1> {
        let mut st = fuzzyloop_samples::StateSample::<1>::zeroed(k);
        st.true_position = [k as f64 * 1e-3];
        st.header.t_publish_ns = 1_000 + k;
        let c = fuzzyloop_samples::CommandSample::<1>::zeroed(k);
        // Every third period without a command (a miss): no command message.
        let c = (!k.is_multiple_of(3)).then_some(&c);
        LogRow::from_samples(0.001, &st, c).with_timing(&st, c)
    }

    /// The messages of an MCAP file (mcap's own reader), as (channel, sequence).
    fn messages(path: &Path) -> Vec<(u16, u32)> {
        let buf = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&buf)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.id, m.sequence)
            })
            .collect()
    }

    /// With MCAP, each CSV segment has its MCAP with exactly its rows (rotation at the same
    /// row), every file finished; the closed state counts the MCAP's rows.
    #[test]
    fn mcap_segments_rotate_with_the_csv_and_hold_its_rows() {
        let dir = scratch("mcap");
        let rot = Rotation {
            size: 8192,
            interval_ns: 0,
        };
        let mut w = SegmentWriter::open(&dir, "k", rot)
            .unwrap()
            .with_mcap("x", 1)
            .unwrap();
        for k in 0..1300u64 {
            let r = row(k);
            w.row(|w| writeln!(w, "{k}")).unwrap();
            w.mcap_row(&r).unwrap();
        }
        let c = w.close(false);
        assert!(c.error.is_none(), "{:?}", c.error);
        assert_eq!(c.mcap_rows, Some(1300));
        assert_eq!(c.mcap_segments.len(), c.segments.len());
        assert!(c.segments.len() > 1, "{:?}", c.segments);
        let mut ks = Vec::new();
        for (csv, m) in c.segments.iter().zip(&c.mcap_segments) {
            assert_eq!(m, &crate::mcap_log::mcap_path(csv));
            let rows: Vec<u32> = std::fs::read_to_string(csv)
                .unwrap()
                .lines()
                .skip(1)
                .map(|l| l.parse().unwrap())
                .collect();
            let msgs = messages(m);
            let states: Vec<u32> = msgs.iter().filter(|m| m.0 == 1).map(|m| m.1).collect();
            let commands: Vec<u32> = msgs.iter().filter(|m| m.0 == 2).map(|m| m.1).collect();
            assert_eq!(states, rows, "{}", m.display());
            let want: Vec<u32> = rows
                .iter()
                .copied()
                .filter(|k| !k.is_multiple_of(3))
                .collect();
            assert_eq!(commands, want);
            ks.extend(rows);
        }
        assert_eq!(ks, (0..1300).collect::<Vec<_>>());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A file cut anywhere (a killed logger) is repaired to its last whole record; the chunks
    /// before the cut stay readable.
    #[test]
    fn repair_cuts_an_mcap_to_whole_records() {
        let dir = scratch("repair");
        let rot = Rotation {
            size: 0,
            interval_ns: 0,
        };
        let mut w = SegmentWriter::open(&dir, "k", rot)
            .unwrap()
            .with_mcap("x", 1)
            .unwrap();
        for k in 0..1200u64 {
            w.row(|w| writeln!(w, "{k}")).unwrap();
            w.mcap_row(&row(k)).unwrap();
        }
        let c = w.close(false);
        let path = c.mcap_segments[0].clone();
        let whole = std::fs::read(&path).unwrap();
        // A finished file is left alone.
        assert_eq!(
            crate::mcap_log::repair_mcap(&path).unwrap(),
            whole.len() as u64
        );
        // Cut in the middle of the second chunk (rows 500..999).
        let cut = whole.len() * 2 / 3;
        std::fs::write(&path, &whole[..cut]).unwrap();
        let kept = crate::mcap_log::repair_mcap(&path).unwrap();
        assert!(kept < cut as u64 && kept > 8);
        let left = std::fs::read(&path).unwrap();
        assert_eq!(left.len() as u64, kept);
        // Read record by record (no summary): whole chunks of FLUSH_ROWS rows each.
        let mut states = 0u64;
        for r in mcap::read::LinearReader::new_with_options(
            &left,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .unwrap()
        {
            if let mcap::records::Record::Chunk { header, data } = r.unwrap() {
                for m in mcap::read::ChunkReader::new(header, &data).unwrap() {
                    if let mcap::records::Record::Message { header, .. } = m.unwrap() {
                        states += u64::from(header.channel_id == 1);
                    }
                }
            }
        }
        assert!(
            states > 0 && states.is_multiple_of(crate::mcap_log::FLUSH_ROWS),
            "{states}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
