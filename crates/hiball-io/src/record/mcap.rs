//! A small MCAP writer and reader (the open container format for timestamped pub/sub messages,
//! <https://mcap.dev/spec>, major version 0), enough for recordings: magic, Header, Schema,
//! Channel and Message records in the data section, Data End with the data section's CRC, a
//! summary section (the schemas and channels again, and Statistics) with Summary Offset records,
//! the Footer with the summary's CRC, and the closing magic. No chunks (they are optional; their
//! compression buys little for JSON written at 2 kHz, and an unchunked file is readable up to the
//! last complete record when the writer is killed).
//!
//! Layout (all integers little-endian; `string` = u32 length + UTF-8, `bytes` = u32 length +
//! bytes, `map` = u32 byte length + entries; every record is `opcode u8, length u64, content`):
//!
//! ```text
//! magic 89 4D 43 41 50 30 0D 0A | Header(0x01) profile, library
//! Schema(0x03) id u16, name, encoding, data:bytes
//! Channel(0x04) id u16, schema_id u16, topic, message_encoding, metadata:map<string,string>
//! Message(0x05) channel_id u16, sequence u32, log_time u64, publish_time u64, data (to the end)
//! DataEnd(0x0F) data_section_crc u32            -- CRC-32 of every byte before this record
//! Schema..., Channel..., Statistics(0x0B), SummaryOffset(0x0E)...   -- the summary section
//! Footer(0x02) summary_start u64, summary_offset_start u64, summary_crc u32 | magic
//! ```
//!
//! The reader checks every length against the bytes that are there, both CRCs and the
//! statistics; a file cut short (a killed writer) is reported as truncated, with what it held
//! up to the last complete record available on request.

use std::collections::BTreeMap;
use std::io::{self, Write};

use hiball_models::{Error, Result};

/// The 8 bytes an MCAP file begins and ends with (major version `0`).
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n'];

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_STATISTICS: u8 = 0x0B;
const OP_SUMMARY_OFFSET: u8 = 0x0E;
const OP_DATA_END: u8 = 0x0F;

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320, as zlib), which MCAP uses.
#[derive(Debug, Clone, Copy)]
pub struct Crc32(u32);

const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

impl Default for Crc32 {
    fn default() -> Self {
        Crc32(0xFFFF_FFFF)
    }
}

impl Crc32 {
    /// Feed bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut c = self.0;
        for &b in bytes {
            c = CRC_TABLE[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
        }
        self.0 = c;
    }
    /// The CRC of everything fed so far.
    pub fn value(&self) -> u32 {
        self.0 ^ 0xFFFF_FFFF
    }
    /// The CRC of `bytes`.
    pub fn of(bytes: &[u8]) -> u32 {
        let mut c = Crc32::default();
        c.update(bytes);
        c.value()
    }
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// The Statistics record of the summary section.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Statistics {
    /// Messages in the file.
    pub message_count: u64,
    /// Schemas.
    pub schema_count: u16,
    /// Channels.
    pub channel_count: u32,
    /// Earliest message log time, ns.
    pub message_start_time: u64,
    /// Latest message log time, ns.
    pub message_end_time: u64,
    /// Messages per channel id.
    pub channel_message_counts: BTreeMap<u16, u64>,
}

/// Writes an MCAP file record by record to any [`Write`]. Call [`McapWriter::finish`] to write
/// the summary and footer; a writer dropped without it leaves a file that reads as truncated.
pub struct McapWriter<W: Write> {
    out: W,
    crc: Crc32,
    pos: u64,
    /// Schema and Channel records as written, repeated in the summary.
    schemas: Vec<Vec<u8>>,
    channels: Vec<Vec<u8>>,
    sequences: Vec<u32>,
    stats: Statistics,
    scratch: Vec<u8>,
}

impl<W: Write> McapWriter<W> {
    /// Start a file: magic and Header (`profile` may be empty, `library` names the writer).
    pub fn new(out: W, profile: &str, library: &str) -> io::Result<Self> {
        let mut w = McapWriter { out, crc: Crc32::default(), pos: 0, schemas: Vec::new(), channels: Vec::new(), sequences: Vec::new(), stats: Statistics::default(), scratch: Vec::with_capacity(4096) };
        w.put(&MAGIC)?;
        let mut content = Vec::new();
        put_str(&mut content, profile);
        put_str(&mut content, library);
        w.record(OP_HEADER, &content)?;
        Ok(w)
    }

    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.out.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }

    fn record(&mut self, op: u8, content: &[u8]) -> io::Result<()> {
        let mut head = [0u8; 9];
        head[0] = op;
        head[1..].copy_from_slice(&(content.len() as u64).to_le_bytes());
        self.put(&head)?;
        self.put(content)
    }

    /// Add a schema (`encoding` e.g. `jsonschema`); returns its id (1, 2, ...; 0 means none).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = self.schemas.len() as u16 + 1;
        let mut c = Vec::with_capacity(data.len() + 64);
        c.extend_from_slice(&id.to_le_bytes());
        put_str(&mut c, name);
        put_str(&mut c, encoding);
        c.extend_from_slice(&(data.len() as u32).to_le_bytes());
        c.extend_from_slice(data);
        self.record(OP_SCHEMA, &c)?;
        self.schemas.push(c);
        self.stats.schema_count += 1;
        Ok(id)
    }

    /// Add a channel on `schema_id` (`message_encoding` e.g. `json`); returns its id (0, 1, ...).
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, message_encoding: &str, metadata: &[(&str, &str)]) -> io::Result<u16> {
        let id = self.channels.len() as u16;
        let mut c = Vec::new();
        c.extend_from_slice(&id.to_le_bytes());
        c.extend_from_slice(&schema_id.to_le_bytes());
        put_str(&mut c, topic);
        put_str(&mut c, message_encoding);
        let mut map = Vec::new();
        for (k, v) in metadata {
            put_str(&mut map, k);
            put_str(&mut map, v);
        }
        c.extend_from_slice(&(map.len() as u32).to_le_bytes());
        c.extend_from_slice(&map);
        self.record(OP_CHANNEL, &c)?;
        self.channels.push(c);
        self.sequences.push(0);
        self.stats.channel_count += 1;
        Ok(id)
    }

    /// Write one message on `channel` (log and publish times in ns).
    pub fn write_message(&mut self, channel: u16, log_time_ns: u64, publish_time_ns: u64, data: &[u8]) -> io::Result<()> {
        let ch = channel as usize;
        if ch >= self.sequences.len() {
            return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("MCAP channel {channel} was never added")));
        }
        let seq = self.sequences[ch];
        self.sequences[ch] = seq.wrapping_add(1);
        let mut head = [0u8; 9 + 22];
        head[0] = OP_MESSAGE;
        head[1..9].copy_from_slice(&(22 + data.len() as u64).to_le_bytes());
        head[9..11].copy_from_slice(&channel.to_le_bytes());
        head[11..15].copy_from_slice(&seq.to_le_bytes());
        head[15..23].copy_from_slice(&log_time_ns.to_le_bytes());
        head[23..31].copy_from_slice(&publish_time_ns.to_le_bytes());
        self.put(&head)?;
        self.put(data)?;
        let s = &mut self.stats;
        if s.message_count == 0 || log_time_ns < s.message_start_time {
            s.message_start_time = log_time_ns;
        }
        s.message_end_time = s.message_end_time.max(log_time_ns);
        s.message_count += 1;
        *s.channel_message_counts.entry(channel).or_insert(0) += 1;
        Ok(())
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.stats.message_count
    }

    /// Bytes written so far.
    pub fn bytes_written(&self) -> u64 {
        self.pos
    }

    /// The underlying writer, without finishing the file (it then reads as truncated).
    pub fn into_inner(self) -> W {
        self.out
    }

    /// Flush the underlying writer (what is flushed survives a killed process).
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Write Data End, the summary section (schemas, channels, statistics), the summary offsets,
    /// the footer and the closing magic; flush; return the writer, the file's length in bytes
    /// and the statistics.
    pub fn finish(mut self) -> io::Result<(W, u64, Statistics)> {
        let data_crc = self.crc.value();
        self.record(OP_DATA_END, &data_crc.to_le_bytes())?;
        let summary_start = self.pos;
        self.crc = Crc32::default();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        for (op, list) in [(OP_SCHEMA, std::mem::take(&mut self.schemas)), (OP_CHANNEL, std::mem::take(&mut self.channels))] {
            if list.is_empty() {
                continue;
            }
            let start = self.pos;
            for c in &list {
                self.record(op, c)?;
            }
            groups.push((op, start, self.pos - start));
        }
        let s = &self.stats;
        let mut c = std::mem::take(&mut self.scratch);
        c.clear();
        c.extend_from_slice(&s.message_count.to_le_bytes());
        c.extend_from_slice(&s.schema_count.to_le_bytes());
        c.extend_from_slice(&s.channel_count.to_le_bytes());
        c.extend_from_slice(&0u32.to_le_bytes()); // attachments
        c.extend_from_slice(&0u32.to_le_bytes()); // metadata records
        c.extend_from_slice(&0u32.to_le_bytes()); // chunks
        c.extend_from_slice(&s.message_start_time.to_le_bytes());
        c.extend_from_slice(&s.message_end_time.to_le_bytes());
        c.extend_from_slice(&(s.channel_message_counts.len() as u32 * 10).to_le_bytes());
        for (ch, n) in &s.channel_message_counts {
            c.extend_from_slice(&ch.to_le_bytes());
            c.extend_from_slice(&n.to_le_bytes());
        }
        let start = self.pos;
        self.record(OP_STATISTICS, &c)?;
        groups.push((OP_STATISTICS, start, self.pos - start));
        let summary_offset_start = self.pos;
        for (op, start, len) in groups {
            let mut c = [0u8; 17];
            c[0] = op;
            c[1..9].copy_from_slice(&start.to_le_bytes());
            c[9..17].copy_from_slice(&len.to_le_bytes());
            self.record(OP_SUMMARY_OFFSET, &c)?;
        }
        // The summary CRC covers the summary and summary-offset sections and the footer up to
        // (not including) the CRC field itself.
        let mut footer = [0u8; 9 + 20];
        footer[0] = OP_FOOTER;
        footer[1..9].copy_from_slice(&20u64.to_le_bytes());
        footer[9..17].copy_from_slice(&summary_start.to_le_bytes());
        footer[17..25].copy_from_slice(&summary_offset_start.to_le_bytes());
        self.crc.update(&footer[..25]);
        let summary_crc = self.crc.value();
        footer[25..29].copy_from_slice(&summary_crc.to_le_bytes());
        self.put(&footer)?;
        self.put(&MAGIC)?;
        self.out.flush()?;
        Ok((self.out, self.pos, self.stats))
    }
}

/// A schema as read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// Its name.
    pub name: String,
    /// Its encoding (`jsonschema`, ...).
    pub encoding: String,
    /// Its text or bytes.
    pub data: Vec<u8>,
}

/// A channel as read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// Schema id (0: none).
    pub schema_id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding (`json`, ...).
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// One message as read: where its data lies in the file's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageRef {
    /// Channel id.
    pub channel: u16,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// Publish time, ns.
    pub publish_time_ns: u64,
    /// Byte range of the message data in the file.
    pub data: (usize, usize),
}

/// An MCAP file read into memory (messages are ranges into [`McapFile::bytes`]).
#[derive(Debug, Clone)]
pub struct McapFile {
    /// The whole file.
    pub bytes: Vec<u8>,
    /// Header profile.
    pub profile: String,
    /// Header library.
    pub library: String,
    /// Schemas by id.
    pub schemas: BTreeMap<u16, Schema>,
    /// Channels by id.
    pub channels: BTreeMap<u16, Channel>,
    /// Messages in file order.
    pub messages: Vec<MessageRef>,
    /// The summary's statistics (`None` for a truncated file).
    pub statistics: Option<Statistics>,
    /// `Some(why)` when the file ends before its footer (a writer that was killed); the
    /// messages are those up to the last complete record.
    pub truncated: Option<String>,
}

impl McapFile {
    /// The data of message `m`.
    pub fn data(&self, m: &MessageRef) -> &[u8] {
        &self.bytes[m.data.0..m.data.1]
    }
    /// The id of the channel on `topic`, if any.
    pub fn channel_id(&self, topic: &str) -> Option<u16> {
        self.channels.iter().find(|(_, c)| c.topic == topic).map(|(id, _)| *id)
    }
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
    /// Offset of `b[0]` in the file, for messages.
    base: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        if self.b.len() - self.at < n {
            return Err(format!("field runs past the end of its record (needs {n} bytes, {} left)", self.b.len() - self.at));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u16(&mut self) -> std::result::Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap_or_default()))
    }
    fn u32(&mut self) -> std::result::Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap_or_default()))
    }
    fn u64(&mut self) -> std::result::Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap_or_default()))
    }
    fn bytes(&mut self) -> std::result::Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    fn string(&mut self) -> std::result::Result<String, String> {
        let b = self.bytes()?;
        String::from_utf8(b.to_vec()).map_err(|_| "string is not UTF-8".to_string())
    }
    fn rest(&mut self) -> (usize, usize) {
        let r = (self.base + self.at, self.base + self.b.len());
        self.at = self.b.len();
        r
    }
}

/// Read an MCAP file from `bytes`; `source` names it in errors.
///
/// A file that ends before its footer is an error naming how far it got, unless
/// `allow_truncated`, when what it holds up to the last complete record is returned with
/// [`McapFile::truncated`] set. Anything else malformed (bad magic, a record running past the
/// end of its section, a CRC or statistics mismatch, chunks, which this reader does not support)
/// is an error naming the byte offset.
pub fn read_mcap(bytes: Vec<u8>, source: &str, allow_truncated: bool) -> Result<McapFile> {
    let err = |at: usize, msg: String| Error::parse(source, 0, format!("byte {at}: {msg}"));
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(Error::parse(source, 0, "not an MCAP file (it does not begin with the MCAP magic bytes)"));
    }
    let mut file = McapFile { bytes: Vec::new(), profile: String::new(), library: String::new(), schemas: BTreeMap::new(), channels: BTreeMap::new(), messages: Vec::new(), statistics: None, truncated: None };
    let mut at = MAGIC.len();
    let mut seen_header = false;
    let mut data_end: Option<usize> = None;
    let mut summary_stats: Option<Statistics> = None;
    let mut footer: Option<(usize, u64, u64, u32)> = None;
    while at < bytes.len() {
        if bytes.len() - at < 9 {
            file.truncated = Some(format!("cut short inside a record header at byte {at} of {}", bytes.len()));
            break;
        }
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap_or_default());
        let start = at + 9;
        let Some(end) = usize::try_from(len).ok().and_then(|l| start.checked_add(l)).filter(|&e| e <= bytes.len()) else {
            file.truncated = Some(format!("cut short inside a record (opcode 0x{op:02x}, {len} bytes) that starts at byte {at} of {}", bytes.len()));
            break;
        };
        let mut c = Cursor { b: &bytes[start..end], at: 0, base: start };
        if !seen_header && op != OP_HEADER {
            return Err(err(at, format!("the first record must be a Header (0x01), found opcode 0x{op:02x}")));
        }
        let in_summary = data_end.is_some();
        let parsed: std::result::Result<(), String> = (|| {
            match op {
                OP_HEADER => {
                    if seen_header {
                        return Err("a second Header record".into());
                    }
                    seen_header = true;
                    file.profile = c.string()?;
                    file.library = c.string()?;
                }
                OP_SCHEMA => {
                    let id = c.u16()?;
                    let s = Schema { name: c.string()?, encoding: c.string()?, data: c.bytes()?.to_vec() };
                    if id == 0 {
                        return Err("schema id 0 is reserved".into());
                    }
                    if let Some(old) = file.schemas.get(&id) {
                        if *old != s {
                            return Err(format!("schema {id} redefined differently"));
                        }
                    }
                    file.schemas.insert(id, s);
                }
                OP_CHANNEL => {
                    let id = c.u16()?;
                    let schema_id = c.u16()?;
                    let topic = c.string()?;
                    let message_encoding = c.string()?;
                    let map = c.bytes()?;
                    let mut mc = Cursor { b: map, at: 0, base: 0 };
                    let mut metadata = BTreeMap::new();
                    while mc.at < map.len() {
                        let k = mc.string()?;
                        metadata.insert(k, mc.string()?);
                    }
                    if schema_id != 0 && !file.schemas.contains_key(&schema_id) {
                        return Err(format!("channel {id} ({topic}) names schema {schema_id}, which was not defined before it"));
                    }
                    let ch = Channel { schema_id, topic, message_encoding, metadata };
                    if let Some(old) = file.channels.get(&id) {
                        if *old != ch {
                            return Err(format!("channel {id} redefined differently"));
                        }
                    }
                    file.channels.insert(id, ch);
                }
                OP_MESSAGE => {
                    if in_summary {
                        return Err("a Message record after Data End".into());
                    }
                    let channel = c.u16()?;
                    let sequence = c.u32()?;
                    let log_time_ns = c.u64()?;
                    let publish_time_ns = c.u64()?;
                    if !file.channels.contains_key(&channel) {
                        return Err(format!("message on channel {channel}, which was not defined before it"));
                    }
                    let data = c.rest();
                    file.messages.push(MessageRef { channel, sequence, log_time_ns, publish_time_ns, data });
                }
                OP_CHUNK => return Err("chunked MCAP files are not supported by this reader (hiball writes none)".into()),
                OP_DATA_END => {
                    let crc = c.u32()?;
                    if crc != 0 {
                        let got = Crc32::of(&bytes[..at]);
                        if got != crc {
                            return Err(format!("data section CRC mismatch (recorded {crc:08x}, contents give {got:08x}): the file is damaged"));
                        }
                    }
                    data_end = Some(at);
                }
                OP_STATISTICS => {
                    let mut s = Statistics { message_count: c.u64()?, schema_count: c.u16()?, channel_count: c.u32()?, ..Statistics::default() };
                    let _attachments = c.u32()?;
                    let _metadata = c.u32()?;
                    let _chunks = c.u32()?;
                    s.message_start_time = c.u64()?;
                    s.message_end_time = c.u64()?;
                    let map = c.bytes()?;
                    let mut mc = Cursor { b: map, at: 0, base: 0 };
                    while mc.at < map.len() {
                        let ch = mc.u16()?;
                        s.channel_message_counts.insert(ch, mc.u64()?);
                    }
                    summary_stats = Some(s);
                }
                OP_FOOTER => {
                    let summary_start = c.u64()?;
                    let summary_offset_start = c.u64()?;
                    let crc = c.u32()?;
                    footer = Some((at, summary_start, summary_offset_start, crc));
                }
                _ => {} // other records (attachments, metadata, indexes, offsets): skipped, as the spec allows
            }
            Ok(())
        })();
        parsed.map_err(|m| err(at, format!("record 0x{op:02x}: {m}")))?;
        at = end;
        if footer.is_some() {
            break;
        }
    }
    match footer {
        Some((footer_at, summary_start, _, crc)) => {
            if bytes.len() - at != MAGIC.len() || bytes[at..] != MAGIC {
                return Err(err(at, "the Footer is not followed by the closing magic bytes (and nothing else)".into()));
            }
            if crc != 0 && summary_start != 0 {
                let s = summary_start as usize;
                let got = Crc32::of(bytes.get(s..footer_at + 25).unwrap_or_default());
                if s > footer_at || got != crc {
                    return Err(err(footer_at, format!("summary CRC mismatch (recorded {crc:08x}, contents give {got:08x}): the file is damaged")));
                }
            }
            if let Some(s) = &summary_stats {
                if s.message_count != file.messages.len() as u64 {
                    return Err(err(footer_at, format!("the statistics count {} messages but the file holds {}: the file is damaged", s.message_count, file.messages.len())));
                }
            }
            file.statistics = summary_stats;
        }
        None => {
            let why = file.truncated.clone().unwrap_or_else(|| format!("ends at byte {} without a Footer", bytes.len()));
            let why = format!("truncated: {why}; the recording was not closed (was its writer killed?); {} complete messages before that point", file.messages.len());
            if !allow_truncated {
                return Err(Error::parse(source, 0, why));
            }
            file.truncated = Some(why);
        }
    }
    file.bytes = bytes;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_standard_check_value() {
        // The CRC-32/ISO-HDLC check value of "123456789".
        assert_eq!(Crc32::of(b"123456789"), 0xCBF4_3926);
    }

    fn sample() -> Vec<u8> {
        let mut w = McapWriter::new(Vec::new(), "", "test").unwrap();
        let s = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let c = w.add_channel(s, "/a", "json", &[("k", "v")]).unwrap();
        for i in 0..5u64 {
            w.write_message(c, 100 + i, 200 + i, format!("{{\"i\":{i}}}").as_bytes()).unwrap();
        }
        w.finish().unwrap().0
    }

    #[test]
    fn round_trip() {
        let f = read_mcap(sample(), "x.mcap", false).unwrap();
        assert_eq!(f.library, "test");
        assert_eq!(f.messages.len(), 5);
        assert_eq!(f.data(&f.messages[3]), b"{\"i\":3}");
        assert_eq!(f.messages[3].sequence, 3);
        assert_eq!(f.messages[3].log_time_ns, 103);
        assert_eq!(f.channels[&0].metadata["k"], "v");
        let s = f.statistics.unwrap();
        assert_eq!((s.message_count, s.message_start_time, s.message_end_time), (5, 100, 104));
        assert!(f.truncated.is_none());
    }

    #[test]
    fn every_truncation_is_reported_and_keeps_the_complete_messages() {
        let full = sample();
        for cut in MAGIC.len()..full.len() {
            let e = read_mcap(full[..cut].to_vec(), "x.mcap", false).unwrap_err().to_string();
            assert!(e.contains("x.mcap") && (e.contains("truncated") || e.contains("Footer")), "cut {cut}: {e}");
            if let Ok(f) = read_mcap(full[..cut].to_vec(), "x.mcap", true) {
                assert!(f.truncated.is_some(), "cut {cut}");
                for m in &f.messages {
                    assert!(m.data.1 <= cut);
                }
            }
        }
    }

    #[test]
    fn every_flipped_byte_in_the_data_is_caught() {
        let full = sample();
        let f = read_mcap(full.clone(), "x.mcap", false).unwrap();
        let (a, b) = f.messages[2].data;
        for i in a..b {
            let mut bad = full.clone();
            bad[i] ^= 0x01;
            let e = read_mcap(bad, "x.mcap", false).unwrap_err().to_string();
            assert!(e.contains("CRC mismatch"), "{e}");
        }
        let mut bad = full.clone();
        bad[0] = b'X';
        assert!(read_mcap(bad, "x.mcap", false).unwrap_err().to_string().contains("not an MCAP file"));
    }
}
