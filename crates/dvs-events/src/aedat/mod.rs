//! AEDAT 4 (iniVation dv) files: events, APS frames and IMU samples.
//!
//! Layout: the line `#!AER-DAT4.0\r\n`; a little-endian u32 length and an `IOHE`
//! flatbuffer (compression, position of the file data table, an XML description of the
//! streams); then packets, each `i32 stream id, u32 size` followed by `size` bytes: a
//! size-prefixed flatbuffer (`EVTS`, `FRME`, `IMUS`, `TRIG`, ...) compressed as the header
//! says (none, an LZ4 frame, or a zstd frame). Reading stops at the file data table, or
//! at the end of the file when there is none. Packets of streams we do not decode
//! (triggers, a second camera) are skipped without decompressing them.

mod schema;

use crate::atomic::file_temp;
use crate::buffer::{DEFAULT_CHUNK, EventBuffer, EventSource, check_times};
use crate::error::{Error, Location, Result};
use crate::types::{Frame, ImuSample, Resolution};
use flatbuffers::FlatBufferBuilder;
use ndarray::Array2;
use schema::{EventPacket, EventStruct, FrameTable, ImuPacket, ImuTable, IoHeader};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

const MAGIC: &[u8] = b"#!AER-DAT4.0\r\n";

/// Packet compression of an AEDAT 4 file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    None,
    Lz4,
    Zstd,
}

/// What one stream of the file carries, from the header's XML description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamInfo {
    pub id: i32,
    /// Flatbuffer identifier: `EVTS`, `FRME`, `IMUS`, `TRIG`, ...
    pub kind: String,
    pub name: String,
    pub resolution: Option<Resolution>,
}

/// One decoded packet.
#[derive(Debug, Clone)]
pub enum Packet {
    Events(EventBuffer),
    Frame(Frame),
    Imu(Vec<ImuSample>),
    /// A packet of a stream this reader does not decode.
    Skipped {
        stream: i32,
    },
}

/// Streaming AEDAT 4 reader: one packet at a time, so memory stays bounded.
#[derive(Debug)]
pub struct AedatReader {
    path: PathBuf,
    file: BufReader<File>,
    file_len: u64,
    pos: u64,
    end: Option<u64>,
    compression: Compression,
    streams: Vec<StreamInfo>,
    events_id: Option<i32>,
    frames_id: Option<i32>,
    imu_id: Option<i32>,
    resolution: Option<Resolution>,
    prev_t: Option<i64>,
    check_order: bool,
    n_events: u64,
    raw: Vec<u8>,
    pending: EventBuffer,
    pending_pos: usize,
    chunk: usize,
}

fn xml_attr<'a>(node: roxmltree::Node<'a, 'a>, key: &str) -> Option<&'a str> {
    node.children()
        .find(|c| c.has_tag_name("attr") && c.attribute("key") == Some(key))
        .and_then(|c| c.text())
}

/// Whether a size-prefixed flatbuffer carries `ident`. Buffers shorter than the size
/// prefix, root offset and identifier (12 bytes) carry none: flatbuffers asserts on them.
fn has_identifier(buf: &[u8], ident: &str) -> bool {
    buf.len() >= 12 && flatbuffers::buffer_has_identifier(buf, ident, true)
}

/// The most bytes one packet may decompress to: 64 MiB, 4 M events (dv writes packets
/// of a few thousand); a 525 KB zstd bomb expanded past 8 GB before this bound.
const MAX_PACKET_BYTES: u64 = 64 << 20;

/// The most bytes an event packet may hold beyond its events: dv's files and ours hold
/// 32 (size prefix, root offset, identifier, table, vector length).
const MAX_PACKET_SLACK: usize = 256;

/// The deepest header XML accepted: dv's headers nest about 5 deep, and the XML parser
/// recurses, so a header nested 100,000 deep overflowed the stack.
const MAX_XML_DEPTH: usize = 256;

/// Whether element tags in `xml` nest deeper than `limit` (a scan of the tags, before
/// the parser sees them; `<?`, `<!` and self-closing tags do not nest, tags inside a
/// comment do: an over-estimate on headers no dv writes).
fn xml_deeper_than(xml: &str, limit: usize) -> bool {
    let b = xml.as_bytes();
    let mut depth = 0usize;
    let mut i = 0;
    while let Some(p) = b[i..].iter().position(|&c| c == b'<') {
        let j = i + p;
        match b.get(j + 1) {
            Some(b'/') => depth = depth.saturating_sub(1),
            Some(b'?' | b'!') | None => {}
            Some(_) => {
                let end = b[j..].iter().position(|&c| c == b'>').map(|q| j + q);
                if end.is_none_or(|e| b[e - 1] != b'/') {
                    depth += 1;
                    if depth > limit {
                        return true;
                    }
                }
            }
        }
        i = j + 1;
    }
    false
}

fn parse_streams(path: &Path, xml: &str) -> Result<Vec<StreamInfo>> {
    let bad = |r: String| Error::corrupt(path, Location::Byte(MAGIC.len() as u64 + 4), r);
    if xml_deeper_than(xml, MAX_XML_DEPTH) {
        return Err(bad(format!(
            "header XML nests deeper than {MAX_XML_DEPTH} elements"
        )));
    }
    let doc = roxmltree::Document::parse(xml).map_err(|e| bad(format!("header XML: {e}")))?;
    let out_info = doc
        .descendants()
        .find(|n| n.has_tag_name("node") && n.attribute("name") == Some("outInfo"))
        .ok_or_else(|| bad("header XML has no outInfo node".into()))?;
    let mut streams = Vec::new();
    for node in out_info.children().filter(|n| n.has_tag_name("node")) {
        let id: i32 = node
            .attribute("name")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("stream node without a numeric name".into()))?;
        let kind = xml_attr(node, "typeIdentifier")
            .ok_or_else(|| bad(format!("stream {id} has no typeIdentifier")))?
            .to_string();
        let name = xml_attr(node, "originalOutputName")
            .unwrap_or("")
            .to_string();
        let info = node
            .children()
            .find(|c| c.has_tag_name("node") && c.attribute("name") == Some("info"));
        let dim = |k: &str| {
            info.and_then(|i| xml_attr(i, k))
                .and_then(|s| s.trim().parse::<u64>().ok())
        };
        let resolution = match (dim("sizeX"), dim("sizeY")) {
            (Some(w), Some(h)) => Some(Resolution::checked(w, h).ok_or_else(|| {
                bad(format!(
                    "stream {id} declares a {w} x {h} sensor: sides must lie in 1..={}",
                    Resolution::MAX_SIDE
                ))
            })?),
            _ => None,
        };
        streams.push(StreamInfo {
            id,
            kind,
            name,
            resolution,
        });
    }
    if streams.is_empty() {
        return Err(bad("header XML describes no stream".into()));
    }
    Ok(streams)
}

impl AedatReader {
    pub fn open(path: &Path) -> Result<Self> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        let file_len = f.metadata().map_err(|e| Error::io(path, e))?.len();
        let mut file = BufReader::with_capacity(1 << 20, f);
        let mut magic = [0u8; 14];
        file.read_exact(&mut magic).map_err(|_| {
            Error::corrupt(
                path,
                Location::Byte(0),
                "shorter than the AEDAT 4 magic line",
            )
        })?;
        if magic != MAGIC {
            return Err(Error::corrupt(
                path,
                Location::Byte(0),
                "not an AEDAT 4 file (bad magic line)",
            ));
        }
        let mut len = [0u8; 4];
        file.read_exact(&mut len).map_err(|_| {
            Error::corrupt(
                path,
                Location::Byte(14),
                "truncated before the header length",
            )
        })?;
        let len = u32::from_le_bytes(len) as u64;
        if 18 + len > file_len {
            return Err(Error::corrupt(
                path,
                Location::Byte(14),
                format!("header length {len} runs past the end of the file ({file_len} bytes)"),
            ));
        }
        // The length word and the header form one size-prefixed flatbuffer; dv aligns
        // the header's fields relative to the length word, so keep it in the buffer.
        let mut hdr = vec![0u8; 4 + len as usize];
        hdr[..4].copy_from_slice(&(len as u32).to_le_bytes());
        file.read_exact(&mut hdr[4..])
            .map_err(|e| Error::io(path, e))?;
        let bad_hdr = |r: String| Error::corrupt(path, Location::Byte(18), r);
        if !has_identifier(&hdr, "IOHE") {
            return Err(bad_hdr("header is not an IOHE flatbuffer".into()));
        }
        let ioh = flatbuffers::size_prefixed_root::<IoHeader<'_>>(&hdr)
            .map_err(|e| bad_hdr(format!("header: {e}")))?;
        let compression = match ioh.compression() {
            0 => Compression::None,
            1 | 2 => Compression::Lz4,
            3 | 4 => Compression::Zstd,
            c => return Err(bad_hdr(format!("unknown compression code {c}"))),
        };
        let fdp = ioh.file_data_position();
        let end = (fdp >= 0).then_some(fdp as u64);
        let streams = parse_streams(path, ioh.description().unwrap_or(""))?;
        let first = |k: &str| streams.iter().filter(|s| s.kind == k).map(|s| s.id).min();
        let events_id = first("EVTS");
        let frames_id = first("FRME");
        let imu_id = first("IMUS");
        let resolution = streams
            .iter()
            .find(|s| Some(s.id) == events_id)
            .and_then(|s| s.resolution)
            .or_else(|| streams.iter().find_map(|s| s.resolution));
        Ok(AedatReader {
            path: path.to_path_buf(),
            file,
            file_len,
            pos: 18 + len,
            end,
            compression,
            streams,
            events_id,
            frames_id,
            imu_id,
            resolution,
            prev_t: None,
            check_order: true,
            n_events: 0,
            raw: Vec::new(),
            pending: EventBuffer::new(),
            pending_pos: 0,
            chunk: DEFAULT_CHUNK,
        })
    }

    pub fn with_chunk_size(mut self, n: usize) -> Self {
        self.chunk = n.max(1);
        self
    }

    /// Accepts decreasing timestamps (for loads that sort afterwards).
    pub fn allow_unordered(mut self) -> Self {
        self.check_order = false;
        self
    }

    pub fn streams(&self) -> &[StreamInfo] {
        &self.streams
    }

    pub fn compression(&self) -> Compression {
        self.compression
    }

    /// Reads the next packet header; `None` at the end of the packet area.
    fn next_header(&mut self) -> Result<Option<(i32, u32, u64)>> {
        if self.end == Some(self.pos) {
            return Ok(None);
        }
        let at = self.pos;
        let mut h = [0u8; 8];
        let mut got = 0;
        while got < 8 {
            let n = self
                .file
                .read(&mut h[got..])
                .map_err(|e| Error::io(&self.path, e))?;
            if n == 0 {
                break;
            }
            got += n;
        }
        if got == 0 && self.end.is_none() {
            return Ok(None);
        }
        if got < 8 {
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                "truncated packet header",
            ));
        }
        let id = i32::from_le_bytes([h[0], h[1], h[2], h[3]]);
        let size = u32::from_le_bytes([h[4], h[5], h[6], h[7]]);
        self.pos += 8;
        if self.pos + size as u64 > self.file_len {
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!(
                    "packet of {size} bytes runs past the end of the file ({} bytes)",
                    self.file_len
                ),
            ));
        }
        if let Some(end) = self.end
            && self.pos + size as u64 > end
        {
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!("packet of {size} bytes runs past the file data table at {end}"),
            ));
        }
        Ok(Some((id, size, at)))
    }

    fn read_payload(&mut self, size: u32, at: u64) -> Result<Vec<u8>> {
        self.raw.resize(size as usize, 0);
        self.file.read_exact(&mut self.raw).map_err(|_| {
            Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!("truncated packet (needs {size} bytes)"),
            )
        })?;
        self.pos += size as u64;
        let bad = |e: std::io::Error| {
            Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!("decompression: {e}"),
            )
        };
        let mut out = Vec::new();
        let got = match self.compression {
            Compression::None => return Ok(self.raw.clone()),
            Compression::Lz4 => lz4_flex::frame::FrameDecoder::new(&self.raw[..])
                .take(MAX_PACKET_BYTES + 1)
                .read_to_end(&mut out),
            Compression::Zstd => zstd::stream::read::Decoder::new(&self.raw[..])
                .and_then(|d| d.take(MAX_PACKET_BYTES + 1).read_to_end(&mut out)),
        }
        .map_err(bad)?;
        if got as u64 > MAX_PACKET_BYTES {
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!(
                    "packet of {size} bytes decompresses to more than {} MiB (a decompression bomb, or not dv's data)",
                    MAX_PACKET_BYTES >> 20
                ),
            ));
        }
        Ok(out)
    }

    fn skip_payload(&mut self, size: u32, at: u64) -> Result<()> {
        self.file
            .seek_relative(size as i64)
            .map_err(|e| Error::io(&self.path, e))?;
        self.pos += size as u64;
        if self.pos > self.file_len {
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                "truncated packet",
            ));
        }
        Ok(())
    }

    /// Reads the next packet; `decode_aux` false skips frames and IMU without decoding.
    fn packet(&mut self, decode_aux: bool) -> Result<Option<Packet>> {
        let Some((id, size, at)) = self.next_header()? else {
            return Ok(None);
        };
        if !self.streams.iter().any(|s| s.id == id) {
            // A packet of a stream the header does not declare is corruption, not data to
            // skip: a flipped stream id silently dropped events.
            let known: Vec<i32> = self.streams.iter().map(|s| s.id).collect();
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!(
                    "packet of stream {id}, which the header does not declare (streams {known:?})"
                ),
            ));
        }
        let wanted = Some(id) == self.events_id
            || (decode_aux && (Some(id) == self.frames_id || Some(id) == self.imu_id));
        if !wanted {
            self.skip_payload(size, at)?;
            return Ok(Some(Packet::Skipped { stream: id }));
        }
        let buf = self.read_payload(size, at)?;
        let ident = if Some(id) == self.events_id {
            "EVTS"
        } else if Some(id) == self.frames_id {
            "FRME"
        } else {
            "IMUS"
        };
        if !has_identifier(&buf, ident) {
            return Err(Error::corrupt(
                &self.path,
                Location::Byte(at),
                format!("packet of stream {id} is not a {ident} flatbuffer"),
            ));
        }
        Ok(Some(match ident {
            "EVTS" => self.event_packet(&buf, at)?,
            "FRME" => self.frame_packet(&buf, at)?,
            _ => self.imu_packet(&buf, at)?,
        }))
    }

    /// An events packet's events, checked against the sensor, the time range and (with
    /// `check_order`) the time order; `at` is the packet's byte offset.
    fn event_packet(&mut self, buf: &[u8], at: u64) -> Result<Packet> {
        let bad = |r: String| Error::corrupt(&self.path, Location::Byte(at), r);
        let p = flatbuffers::size_prefixed_root::<EventPacket<'_>>(buf)
            .map_err(|e| bad(e.to_string()))?;
        let bytes = p.element_bytes();
        let n = bytes.len() / 16;
        // dv's packets and ours hold 32 bytes besides the events; many more means the
        // element count was cut (an edited count silently dropped events).
        if buf.len() > 16 * n + MAX_PACKET_SLACK {
            return Err(bad(format!(
                "packet of {} bytes declares {n} events ({} bytes)",
                buf.len(),
                16 * n
            )));
        }
        let mut out = EventBuffer::with_capacity(n);
        let res = self.resolution;
        let mut prev = self.prev_t.unwrap_or(i64::MIN);
        for (k, e) in bytes.chunks_exact(16).enumerate() {
            let t = i64::from_le_bytes([e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7]]);
            let x = i16::from_le_bytes([e[8], e[9]]);
            let y = i16::from_le_bytes([e[10], e[11]]);
            let idx = self.n_events + k as u64;
            let inside = match res {
                Some(r) => r.contains(x as i64, y as i64),
                None => x >= 0 && y >= 0,
            };
            if !inside {
                let r = res.unwrap_or(Resolution::new(u16::MAX, u16::MAX));
                return Err(Error::OutOfBounds {
                    path: self.path.clone(),
                    at: Location::Event(idx),
                    x: x as i64,
                    y: y as i64,
                    width: r.width,
                    height: r.height,
                });
            }
            if t.unsigned_abs() > crate::MAX_TIME_US as u64 {
                return Err(Error::TimeOutOfRange {
                    path: self.path.clone(),
                    at: Location::Event(idx),
                    what: "timestamp",
                    t,
                });
            }
            if self.check_order && t < prev {
                return Err(Error::Unordered {
                    path: self.path.clone(),
                    at: Location::Event(idx),
                    prev,
                    t,
                });
            }
            prev = t;
            out.t.push(t);
            out.x.push(x as u16);
            out.y.push(y as u16);
            out.on.push(e[12] != 0);
        }
        self.n_events += n as u64;
        if n > 0 {
            self.prev_t = Some(prev);
        }
        Ok(Packet::Events(out))
    }

    /// A frame packet's image, as gray (BGR(A) to luma); `at` is its byte offset.
    fn frame_packet(&self, buf: &[u8], at: u64) -> Result<Packet> {
        let bad = |r: String| Error::corrupt(&self.path, Location::Byte(at), r);
        let f = flatbuffers::size_prefixed_root::<FrameTable<'_>>(buf)
            .map_err(|e| bad(e.to_string()))?;
        let (w, h) = (f.width().max(0) as usize, f.height().max(0) as usize);
        let ch = match f.format() {
            0 => 1,
            16 => 3,
            24 => 4,
            other => return Err(bad(format!("unknown frame format {other}"))),
        };
        let px = f.pixels();
        if px.len() != w * h * ch {
            return Err(bad(format!(
                "frame of {w} x {h} x {ch} needs {} pixels bytes, has {}",
                w * h * ch,
                px.len()
            )));
        }
        let gray: Vec<u8> = if ch == 1 {
            px.to_vec()
        } else {
            // BGR(A) to luma, ITU-R BT.601 weights.
            px.chunks_exact(ch)
                .map(|c| {
                    (0.114 * c[0] as f32 + 0.587 * c[1] as f32 + 0.299 * c[2] as f32).round() as u8
                })
                .collect()
        };
        let image = Array2::from_shape_vec((h, w), gray).map_err(|e| bad(e.to_string()))?;
        let (eb, ee) = (f.exposure_begin_t(), f.exposure_end_t());
        check_times(
            &self.path,
            &[f.t(), eb, ee],
            |_| Location::Byte(at),
            "frame time",
        )?;
        let _ = (f.offset_x(), f.offset_y());
        Ok(Packet::Frame(Frame {
            t: f.t(),
            exposure: (ee > eb || eb != 0).then_some((eb, ee)),
            image,
        }))
    }

    /// An IMU packet's samples; `at` is its byte offset.
    fn imu_packet(&self, buf: &[u8], at: u64) -> Result<Packet> {
        let bad = |r: String| Error::corrupt(&self.path, Location::Byte(at), r);
        let p = flatbuffers::size_prefixed_root::<ImuPacket<'_>>(buf)
            .map_err(|e| bad(e.to_string()))?;
        let mut out = Vec::new();
        if let Some(el) = p.elements() {
            for s in el.iter() {
                check_times(&self.path, &[s.t()], |_| Location::Byte(at), "IMU time")?;
                out.push(ImuSample {
                    t: s.t(),
                    accel: ImuTable::VT_ACC.map(|vt| s.f(vt)),
                    gyro: ImuTable::VT_GYRO.map(|vt| s.f(vt)),
                });
            }
        }
        Ok(Packet::Imu(out))
    }

    /// The next packet of any stream, decoded where this reader knows the stream.
    pub fn next_packet(&mut self) -> Result<Option<Packet>> {
        self.packet(true)
    }
}

impl EventSource for AedatReader {
    fn resolution(&self) -> Option<Resolution> {
        self.resolution
    }

    fn read_chunk(&mut self, out: &mut EventBuffer) -> Result<usize> {
        out.clear();
        while out.len() < self.chunk {
            if self.pending_pos < self.pending.len() {
                let take = (self.chunk - out.len()).min(self.pending.len() - self.pending_pos);
                let r = self.pending_pos..self.pending_pos + take;
                if let Some(s) = self.pending.get_range(r) {
                    out.extend_from_slice(s);
                }
                self.pending_pos += take;
                continue;
            }
            match self.packet(false)? {
                None => break,
                Some(Packet::Events(b)) => {
                    self.pending = b;
                    self.pending_pos = 0;
                }
                Some(_) => {}
            }
        }
        Ok(out.len())
    }
}

/// Writes AEDAT 4 files: stream 0 events, 1 frames, 2 IMU. The file appears atomically
/// at [`AedatWriter::finish`]; a writer dropped before that leaves nothing behind.
#[derive(Debug)]
pub struct AedatWriter {
    target: PathBuf,
    tmp: PathBuf,
    w: Option<BufWriter<File>>,
    compression: Compression,
}

/// Events per packet written by [`AedatWriter::write_events`].
pub const EVENTS_PER_PACKET: usize = 4096;

impl AedatWriter {
    pub fn create(path: &Path, resolution: Resolution, compression: Compression) -> Result<Self> {
        let tmp = file_temp(path)?;
        let f = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let mut w = BufWriter::with_capacity(1 << 20, f);
        let (sx, sy) = (resolution.width, resolution.height);
        let comp = match compression {
            Compression::None => "NONE",
            Compression::Lz4 => "LZ4",
            Compression::Zstd => "ZSTD",
        };
        let stream = |id: u32, name: &str, kind: &str, size: bool| {
            let dims = if size {
                format!(
                    "<attr key=\"sizeX\" type=\"int\">{sx}</attr><attr key=\"sizeY\" type=\"int\">{sy}</attr>"
                )
            } else {
                String::new()
            };
            format!(
                "<node name=\"{id}\" path=\"/outInfo/{id}/\"><attr key=\"compression\" type=\"string\">{comp}</attr>\
                 <attr key=\"originalModuleName\" type=\"string\">spikeflow</attr>\
                 <attr key=\"originalOutputName\" type=\"string\">{name}</attr>\
                 <attr key=\"typeIdentifier\" type=\"string\">{kind}</attr>\
                 <node name=\"info\" path=\"/outInfo/{id}/info/\">{dims}</node></node>"
            )
        };
        let xml = format!(
            "<dv version=\"2.0\"><node name=\"outInfo\" path=\"/outInfo/\">{}{}{}</node></dv>",
            stream(0, "events", "EVTS", true),
            stream(1, "frames", "FRME", true),
            stream(2, "imu", "IMUS", false)
        );
        let mut fbb = FlatBufferBuilder::new();
        let desc = fbb.create_string(&xml);
        let start = fbb.start_table();
        let code = match compression {
            Compression::None => 0i32,
            Compression::Lz4 => 1,
            Compression::Zstd => 3,
        };
        fbb.push_slot::<i32>(IoHeader::VT_COMPRESSION, code, 0);
        fbb.push_slot::<i64>(IoHeader::VT_FILE_DATA_POSITION, -1, 0);
        fbb.push_slot_always(IoHeader::VT_DESCRIPTION, desc);
        let root = fbb.end_table(start);
        fbb.finish_size_prefixed(root, Some("IOHE"));
        let io = |e| Error::io(&tmp, e);
        w.write_all(MAGIC).map_err(io)?;
        w.write_all(fbb.finished_data()).map_err(io)?;
        Ok(AedatWriter {
            target: path.to_path_buf(),
            tmp,
            w: Some(w),
            compression,
        })
    }

    fn packet(&mut self, stream: i32, data: &[u8]) -> Result<()> {
        let payload = match self.compression {
            Compression::None => data.to_vec(),
            Compression::Lz4 => {
                let mut enc = lz4_flex::frame::FrameEncoder::new(Vec::new());
                enc.write_all(data).map_err(|e| Error::io(&self.tmp, e))?;
                enc.finish()
                    .map_err(|e| Error::io(&self.tmp, std::io::Error::other(e)))?
            }
            Compression::Zstd => {
                zstd::bulk::compress(data, 3).map_err(|e| Error::io(&self.tmp, e))?
            }
        };
        let w = self
            .w
            .as_mut()
            .ok_or_else(|| Error::InvalidArgument("AEDAT writer already finished".into()))?;
        let io = |e| Error::io(&self.tmp, e);
        w.write_all(&stream.to_le_bytes()).map_err(io)?;
        w.write_all(&(payload.len() as u32).to_le_bytes())
            .map_err(io)?;
        w.write_all(&payload).map_err(io)
    }

    /// Writes events in packets of [`EVENTS_PER_PACKET`].
    pub fn write_events(&mut self, events: crate::EventSlice<'_>) -> Result<()> {
        let mut i = 0;
        while i < events.len() {
            let j = (i + EVENTS_PER_PACKET).min(events.len());
            let structs: Vec<EventStruct> = (i..j)
                .map(|k| {
                    EventStruct::new(
                        events.t[k],
                        events.x[k] as i16,
                        events.y[k] as i16,
                        events.on[k],
                    )
                })
                .collect();
            let mut fbb = FlatBufferBuilder::with_capacity(16 * structs.len() + 64);
            let v = fbb.create_vector(&structs);
            let start = fbb.start_table();
            fbb.push_slot_always(EventPacket::VT_ELEMENTS, v);
            let root = fbb.end_table(start);
            fbb.finish_size_prefixed(root, Some("EVTS"));
            let data = fbb.finished_data().to_vec();
            self.packet(0, &data)?;
            i = j;
        }
        Ok(())
    }

    /// Writes one gray frame.
    pub fn write_frame(&mut self, f: &Frame) -> Result<()> {
        let (h, w) = f.image.dim();
        let px: Vec<u8> = f.image.iter().copied().collect();
        let mut fbb = FlatBufferBuilder::with_capacity(px.len() + 128);
        let pixels = fbb.create_vector(&px);
        let (eb, ee) = f.exposure.unwrap_or((0, 0));
        let start = fbb.start_table();
        fbb.push_slot::<i64>(FrameTable::VT_T, f.t, 0);
        fbb.push_slot::<i64>(FrameTable::VT_BEGIN_T, eb, 0);
        fbb.push_slot::<i64>(FrameTable::VT_END_T, ee, 0);
        fbb.push_slot::<i64>(FrameTable::VT_EXPOSURE_BEGIN_T, eb, 0);
        fbb.push_slot::<i64>(FrameTable::VT_EXPOSURE_END_T, ee, 0);
        fbb.push_slot::<i16>(FrameTable::VT_WIDTH, w as i16, 0);
        fbb.push_slot::<i16>(FrameTable::VT_HEIGHT, h as i16, 0);
        fbb.push_slot_always(FrameTable::VT_PIXELS, pixels);
        let root = fbb.end_table(start);
        fbb.finish_size_prefixed(root, Some("FRME"));
        let data = fbb.finished_data().to_vec();
        self.packet(1, &data)
    }

    /// Writes IMU samples as one packet.
    pub fn write_imu(&mut self, samples: &[ImuSample]) -> Result<()> {
        let mut fbb = FlatBufferBuilder::with_capacity(64 * samples.len() + 64);
        let mut offs = Vec::with_capacity(samples.len());
        for s in samples {
            let start = fbb.start_table();
            fbb.push_slot::<i64>(ImuTable::VT_T, s.t, 0);
            for (vt, v) in ImuTable::VT_ACC.iter().zip(s.accel) {
                fbb.push_slot::<f32>(*vt, v, 0.0);
            }
            for (vt, v) in ImuTable::VT_GYRO.iter().zip(s.gyro) {
                fbb.push_slot::<f32>(*vt, v, 0.0);
            }
            offs.push(fbb.end_table(start));
        }
        let v = fbb.create_vector(&offs);
        let start = fbb.start_table();
        fbb.push_slot_always(ImuPacket::VT_ELEMENTS, v);
        let root = fbb.end_table(start);
        fbb.finish_size_prefixed(root, Some("IMUS"));
        let data = fbb.finished_data().to_vec();
        self.packet(2, &data)
    }

    /// Flushes and renames the file into place.
    pub fn finish(mut self) -> Result<()> {
        let w = self
            .w
            .take()
            .ok_or_else(|| Error::InvalidArgument("AEDAT writer already finished".into()))?;
        let f = w
            .into_inner()
            .map_err(|e| Error::io(&self.tmp, e.into_error()))?;
        f.sync_all().map_err(|e| Error::io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.target).map_err(|e| Error::io(&self.target, e))
    }
}

impl Drop for AedatWriter {
    fn drop(&mut self) {
        if self.w.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes a whole recording as one AEDAT 4 file, packets interleaved in time order.
pub fn write_aedat(
    path: &Path,
    resolution: Resolution,
    compression: Compression,
    events: &EventBuffer,
    frames: &[Frame],
    imu: &[ImuSample],
) -> Result<()> {
    let mut w = AedatWriter::create(path, resolution, compression)?;
    let all = events.as_slice();
    let mut ev_i = 0usize;
    let mut imu_i = 0usize;
    // Interleave: before each frame, the events and IMU samples that precede it.
    for f in frames.iter().map(Some).chain(std::iter::once(None)) {
        // After the last frame, everything left (an event at i64::MAX included).
        let before = |t: i64| f.is_none_or(|f| t < f.t);
        let ev_j = ev_i + all.t[ev_i..].partition_point(|&t| before(t));
        if let Some(s) = all.get_range(ev_i..ev_j) {
            w.write_events(s)?;
        }
        ev_i = ev_j;
        let imu_j = imu_i + imu[imu_i..].partition_point(|s| before(s.t));
        if imu_j > imu_i {
            w.write_imu(&imu[imu_i..imu_j])?;
        }
        imu_i = imu_j;
        if let Some(f) = f {
            w.write_frame(f)?;
        }
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    #[test]
    fn header_xml_nested_100000_deep_is_an_error_not_a_stack_overflow() {
        let n = 100_000;
        let xml = format!("{}{}", "<node>".repeat(n), "</node>".repeat(n));
        let e = super::parse_streams(std::path::Path::new("deep.aedat4"), &xml).unwrap_err();
        assert!(e.to_string().contains("deep.aedat4"), "{e}");
        // Self-closing tags, declarations and closings do not nest; 256 levels are fine.
        assert!(!super::xml_deeper_than(
            "<?xml?><!DOCTYPE x><a><b/><b x=\"1\"/></a>",
            1
        ));
        let ok = format!("{}{}", "<a>".repeat(256), "</a>".repeat(256));
        assert!(!super::xml_deeper_than(&ok, 256) && super::xml_deeper_than(&ok, 255));
    }
}
