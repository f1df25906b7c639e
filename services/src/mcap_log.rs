//! The MCAP side of the log (`logging.format = "both"`): one MCAP file per CSV segment
//! (`log.mcap` beside `log.csv`, `log-2.mcap` beside `log-2.csv`, …), the same rows as JSON
//! messages on `/fuzzyloop/<instance>/state` and `/command` (schemas and encoding:
//! `fuzzyloop_telemetry`, shared with `fuzzyloop live`). docs/log-format.md, "MCAP".
//!
//! Chunked, zstd-compressed, single-threaded (the logger is one non-real-time thread). The
//! writer hands the file whole records only: it buffers in memory and writes to the file
//! after each finished chunk (every [`FLUSH_ROWS`] rows at the latest), so that
//! - after a write error (a full disk) the file is cut back to the last chunk that reached it
//!   whole: a valid MCAP without summary, every message in it readable;
//! - a logger killed at any instant leaves at most a cut final record, which
//!   [`repair_mcap`] (the supervisor, after the logger's death) removes.
//!
//! A SIGTERM/SIGINT (or the plant's end) finishes the file: summary, indexes, footer.

use fuzzyloop_engine::LogRow;
use fuzzyloop_telemetry as tm;
use mcap::records::MessageHeader;
use mcap::write::NoSeek;
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// Rows per chunk at most: what a SIGKILLed logger can lose from its MCAP (0.5 s at 1 kHz).
pub const FLUSH_ROWS: u64 = 500;
/// MCAP magic (start and end of a file).
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// What the mcap writer produced and the file has not taken yet.
struct Pending {
    buf: Vec<u8>,
}

/// The writer's sink: appends to [`Pending`] (the logger moves it to the file).
struct Sink(Rc<RefCell<Pending>>);

impl Write for Sink {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().buf.extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The MCAP file of one segment.
pub struct McapSegment {
    path: PathBuf,
    file: File,
    pending: Rc<RefCell<Pending>>,
    writer: mcap::Writer<NoSeek<Sink>>,
    state_channel: u16,
    command_channel: u16,
    /// Bytes in the file (a record boundary).
    written: u64,
    /// Rows given to the writer / rows whose messages are in the file.
    rows: u64,
    rows_in_file: u64,
    scratch: Vec<u8>,
}

fn io_err(e: mcap::McapError) -> std::io::Error {
    match e {
        mcap::McapError::Io(e) => e,
        e => std::io::Error::other(e.to_string()),
    }
}

/// A JSON channel of `topic` with `schema`.
fn channel(
    w: &mut mcap::Writer<NoSeek<Sink>>,
    topic: &str,
    schema: &tm::MessageSchema,
) -> std::io::Result<u16> {
    let sid = w
        .add_schema(&schema.name, tm::SCHEMA_ENCODING, schema.data.as_bytes())
        .map_err(io_err)?;
    w.add_channel(sid, topic, tm::MESSAGE_ENCODING, &BTreeMap::new())
        .map_err(io_err)
}

/// The MCAP path of a CSV segment: `log-3.csv` → `log-3.mcap`.
pub fn mcap_path(csv: &Path) -> PathBuf {
    csv.with_extension("mcap")
}

impl McapSegment {
    /// Create the MCAP beside CSV segment `csv` (`create_new`: never overwrites) for an
    /// instance with `dof` joints.
    pub fn create(csv: &Path, instance: &str, dof: usize) -> std::io::Result<Self> {
        let path = mcap_path(csv);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)?;
        let pending = Rc::new(RefCell::new(Pending {
            buf: Vec::with_capacity(1 << 16),
        }));
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .library(format!("fuzzyloop {}", fuzzyloop_ipc::build_id()))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            // Chunks end only where we say (every FLUSH_ROWS rows), so the rows in the file
            // are known exactly.
            .chunk_size(None)
            // The writer buffers each chunk and writes it whole (no seeking back into the
            // file): the file only ever receives whole records.
            .disable_seeking(true)
            .create(NoSeek::new(Sink(Rc::clone(&pending))))
            .map_err(io_err)?;
        let state_channel = channel(
            &mut writer,
            &tm::topic(instance, "state"),
            &tm::state_schema(dof),
        )?;
        let command_channel = channel(
            &mut writer,
            &tm::topic(instance, "command"),
            &tm::command_schema(dof),
        )?;
        let mut s = Self {
            path,
            file,
            pending,
            writer,
            state_channel,
            command_channel,
            written: 0,
            rows: 0,
            rows_in_file: 0,
            scratch: Vec::with_capacity(1024),
        };
        s.commit()?;
        Ok(s)
    }

    /// This segment's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes written or waiting (the segment's size for rotation, roughly).
    pub fn bytes(&self) -> u64 {
        self.written + self.pending.borrow().buf.len() as u64
    }

    /// Rows whose messages are in the file.
    pub fn rows_in_file(&self) -> u64 {
        self.rows_in_file
    }

    /// Move what the writer produced to the file, whole. After a failed write the file may
    /// hold part of it: `written` still marks the last whole record ([`Self::close`] cuts there).
    fn commit(&mut self) -> std::io::Result<()> {
        let mut p = self.pending.borrow_mut();
        if p.buf.is_empty() {
            return Ok(());
        }
        self.file.write_all(&p.buf)?;
        self.written += p.buf.len() as u64;
        p.buf.clear();
        Ok(())
    }

    /// The messages of one row: its state, and its command when it has one (log time = the
    /// publish time of each sample, sequence = k mod 2^32).
    pub fn row<const N: usize>(&mut self, row: &LogRow<N>) -> std::io::Result<()> {
        self.scratch.clear();
        tm::write_state(&mut self.scratch, row);
        let t = tm::state_log_time(row);
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: self.state_channel,
                    sequence: row.k as u32,
                    log_time: t,
                    publish_time: t,
                },
                &self.scratch,
            )
            .map_err(io_err)?;
        self.scratch.clear();
        if tm::write_command(&mut self.scratch, row) {
            let t = tm::command_log_time(row);
            self.writer
                .write_to_known_channel(
                    &MessageHeader {
                        channel_id: self.command_channel,
                        sequence: row.k as u32,
                        log_time: t,
                        publish_time: t,
                    },
                    &self.scratch,
                )
                .map_err(io_err)?;
        }
        self.rows += 1;
        if self.rows - self.rows_in_file >= FLUSH_ROWS {
            // End the chunk: it (and its message indexes) go to the file whole.
            self.writer.flush().map_err(io_err)?;
            self.commit()?;
            self.rows_in_file = self.rows;
        }
        Ok(())
    }

    /// Finish the file (summary, footer) and fsync; after a write error (`failed`) cut it
    /// back to its last whole record instead (readable without summary). Returns the rows
    /// whose messages are in the file.
    pub fn close(mut self, failed: bool) -> (u64, Option<String>) {
        let path = self.path.display().to_string();
        let mut error = None;
        let mut cut = failed;
        if !failed {
            match self
                .writer
                .finish()
                .map_err(io_err)
                .and_then(|_| self.commit())
            {
                Ok(()) => self.rows_in_file = self.rows,
                Err(e) => {
                    error = Some(format!("finishing {path} failed: {e}"));
                    cut = true;
                }
            }
        }
        // Without a summary: what the writer still holds is dropped, never written.
        let McapSegment {
            file,
            writer,
            written,
            rows_in_file,
            ..
        } = self;
        drop(writer.into_inner());
        if cut {
            if let Err(e) = file.set_len(written) {
                error.get_or_insert(format!("cutting {path} to whole records failed: {e}"));
            }
        }
        if let Err(e) = file.sync_all() {
            error.get_or_insert(format!("fsync of {path} failed: {e}"));
        }
        (rows_in_file, error)
    }
}

/// Cut an MCAP left by a logger that died back to its last whole record (a file without
/// summary, which readers read to its end; `mcap recover` adds the index). Returns the bytes
/// kept; a finished file (footer and end magic) is left alone.
pub fn repair_mcap(path: &Path) -> std::io::Result<u64> {
    // Not through a symlink (the repair truncates: never a link's target), regular only.
    let (mut f, len) = fuzzyloop_engine::safe_file::open_regular(path, true)?;
    let mut magic = [0u8; 8];
    if len < 8 || f.read_exact(&mut magic).is_err() || &magic != MAGIC {
        // Not even the magic: nothing a reader could use.
        f.set_len(0)?;
        return Ok(0);
    }
    let mut end = 8u64;
    let mut head = [0u8; 9];
    while end + 9 <= len {
        f.seek(SeekFrom::Start(end))?;
        f.read_exact(&mut head)?;
        let body = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        let next = end.saturating_add(9).saturating_add(body);
        if next > len {
            break;
        }
        end = next;
        // Footer (opcode 0x02): the file was finished; its end magic follows.
        if head[0] == 0x02 && end + 8 <= len {
            return Ok(len);
        }
    }
    f.set_len(end)?;
    f.sync_all()?;
    Ok(end)
}
