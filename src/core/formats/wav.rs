//! WAV reading and writing: RIFF/WAVE and RF64/BW64 files holding PCM (8/16/24/32-bit) or IEEE
//! float (32/64-bit) samples, plain or `WAVE_FORMAT_EXTENSIBLE`.
//!
//! [`read_info`] parses only the header of any `Read + Seek` (so an upload can be checked without
//! loading it), [`decode`] and [`read`] return the samples de-interleaved into one `Vec<f64>` per
//! channel scaled to [-1, 1], and [`encode`] writes every supported format.
//!
//! What does not live here: compressed codecs (ADPCM, µ-law, MP3, …), big-endian RIFX,
//! resampling, file-system access, and any meaning of channels (mic order is the caller's).
//!
//! Reading is lenient where real lab files are often sloppy, and strict elsewhere:
//! - unknown chunks (`LIST`, `fact`, `bext`, `JUNK`, `cue `, …) are skipped, honouring the pad
//!   byte after an odd-sized chunk; `fmt ` may come before or after `data`;
//! - the RIFF size field and the fmt byte rate are not checked, since many writers get them wrong;
//! - a `data` size of `0xFFFFFFFF`, or of 0 while the RIFF size is a placeholder too (0,
//!   `0xFFFFFFFF`, or ending before the samples), is what a streaming recorder leaves when it
//!   stops before finalising the header: the samples are then taken to run to the end of the
//!   stream;
//! - a trailing partial frame is ignored;
//! - a chunk declaring more bytes than the stream holds is refused as truncated, and nothing in
//!   the input can make this module panic or allocate more than the samples actually present.

use std::fmt;
use std::io::{self, Cursor, Read, Seek, SeekFrom};

const TAG_PCM: u16 = 0x0001;
const TAG_IEEE_FLOAT: u16 = 0x0003;
const TAG_EXTENSIBLE: u16 = 0xFFFE;

/// Bytes 2..16 of the `KSDATAFORMAT_SUBTYPE_*` GUIDs whose first two bytes are a format tag
/// (`{0000xxxx-0000-0010-8000-00AA00389B71}`).
const SUBTYPE_TAIL: [u8; 14] =
    [0x00, 0x00, 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xAA, 0x00, 0x38, 0x9B, 0x71];

/// Bytes 2..16 of the ambisonic B-format sub-types (`{0000000x-0721-11D3-8644-C8C1CA000000}`).
const AMBISONIC_TAIL: [u8; 14] =
    [0x00, 0x00, 0x21, 0x07, 0xD3, 0x11, 0x86, 0x44, 0xC8, 0xC1, 0xCA, 0x00, 0x00, 0x00];

/// A 32-bit size field meaning "unknown" (streaming recorders) or "see ds64" (RF64).
const SIZE_PLACEHOLDER: u32 = 0xFFFF_FFFF;

/// Chunks walked before giving up: real files have a few dozen at most, so more means garbage
/// crafted to make the reader spin.
const MAX_CHUNKS: usize = 10_000;

/// Bytes read per call by [`read`] (rounded down to whole frames).
const READ_BLOCK_BYTES: u64 = 1 << 16;

/// Length of a `WAVE_FORMAT_EXTENSIBLE` fmt chunk, the longest we need to look at.
const FMT_EXTENSIBLE_BYTES: usize = 40;

/// How one sample is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SampleFormat {
    /// Unsigned 8-bit PCM, 128 = silence.
    U8,
    /// Signed 16-bit PCM.
    I16,
    /// Signed 24-bit PCM, packed in 3 bytes.
    I24,
    /// Signed 32-bit PCM.
    I32,
    /// 32-bit IEEE float.
    F32,
    /// 64-bit IEEE float.
    F64,
}

impl SampleFormat {
    /// Every format, in order of size.
    pub const ALL: [SampleFormat; 6] =
        [Self::U8, Self::I16, Self::I24, Self::I32, Self::F32, Self::F64];

    /// Bits per sample (the container size).
    pub const fn bits(self) -> u16 {
        match self {
            Self::U8 => 8,
            Self::I16 => 16,
            Self::I24 => 24,
            Self::I32 | Self::F32 => 32,
            Self::F64 => 64,
        }
    }

    /// Bytes per sample.
    pub const fn bytes(self) -> u16 {
        self.bits() / 8
    }

    /// Whether samples are IEEE floats rather than integers.
    pub const fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    const fn tag(self) -> u16 {
        if self.is_float() { TAG_IEEE_FLOAT } else { TAG_PCM }
    }

    fn from_tag(tag: u16, bits: u16) -> Result<Self, WavError> {
        match (tag, bits) {
            (TAG_PCM, 8) => Ok(Self::U8),
            (TAG_PCM, 16) => Ok(Self::I16),
            (TAG_PCM, 24) => Ok(Self::I24),
            (TAG_PCM, 32) => Ok(Self::I32),
            (TAG_PCM, _) => {
                Err(WavError::UnsupportedBits { kind: "PCM", bits, allowed: "8, 16, 24 or 32" })
            }
            (TAG_IEEE_FLOAT, 32) => Ok(Self::F32),
            (TAG_IEEE_FLOAT, 64) => Ok(Self::F64),
            (TAG_IEEE_FLOAT, _) => {
                Err(WavError::UnsupportedBits { kind: "IEEE float", bits, allowed: "32 or 64" })
            }
            _ => Err(WavError::UnsupportedFormatTag { tag, name: tag_name(tag) }),
        }
    }
}

impl fmt::Display for SampleFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::U8 => "8-bit unsigned PCM",
            Self::I16 => "16-bit PCM",
            Self::I24 => "24-bit PCM",
            Self::I32 => "32-bit PCM",
            Self::F32 => "32-bit float",
            Self::F64 => "64-bit float",
        })
    }
}

/// What a WAV header says, checked against the length of the stream it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WavInfo {
    /// Storage of one sample.
    pub format: SampleFormat,
    /// Significant bits per sample: `format.bits()` except in extensible files that say fewer
    /// (e.g. 20 bits in a 24-bit container; the samples are still scaled by the container).
    pub valid_bits: u16,
    /// Channels per frame (at least 1).
    pub channels: u16,
    /// Frames per second (at least 1).
    pub sample_rate_hz: u32,
    /// Whole frames of sample data.
    pub frames: u64,
    /// Whether the fmt chunk is `WAVE_FORMAT_EXTENSIBLE`.
    pub extensible: bool,
    /// The speaker mask of an extensible file (0 = no speaker assignment).
    pub channel_mask: Option<u32>,
    /// Stream position of the first sample byte.
    pub data_offset: u64,
    /// Bytes of sample data used: `frames` whole frames, starting at `data_offset`.
    pub data_bytes: u64,
}

impl WavInfo {
    /// Length of the recording in seconds.
    pub fn duration_s(&self) -> f64 {
        self.frames as f64 / f64::from(self.sample_rate_hz.max(1))
    }

    /// Bytes per frame (`channels × format.bytes()`, the fmt chunk's block align).
    pub fn bytes_per_frame(&self) -> u32 {
        u32::from(self.channels) * u32::from(self.format.bytes())
    }
}

/// A decoded WAV file.
#[derive(Debug, Clone, PartialEq)]
pub struct Wav {
    /// The header.
    pub info: WavInfo,
    /// One vector per channel, each `info.frames` long, in [-1, 1] for PCM (floats as stored).
    pub channels: Vec<Vec<f64>>,
}

/// Why a WAV file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum WavError {
    /// The underlying reader failed.
    #[error("could not read the WAV data: {0}")]
    Io(#[from] io::Error),
    /// The bytes are not a RIFF/WAVE file at all.
    #[error("not a RIFF/WAVE file (starts with \"{start}\"){hint}")]
    NotWav {
        /// The first bytes, escaped.
        start: String,
        /// What the bytes look like instead, if recognisable (starts with "; ").
        hint: &'static str,
    },
    /// A big-endian RIFX file.
    #[error("big-endian RIFX WAV files are not supported; export as little-endian RIFF/WAVE")]
    BigEndian,
    /// A chunk other than `data` runs past the end of the stream.
    #[error(
        "{id} chunk declares {} bytes but only {} are present (truncated file?)",
        group_digits(.declared),
        group_digits(.present)
    )]
    ChunkTruncated {
        /// The chunk id, escaped.
        id: String,
        /// Size in the chunk header.
        declared: u64,
        /// Bytes left in the stream after the chunk header.
        present: u64,
    },
    /// The `data` chunk runs past the end of the stream.
    #[error(
        "declares {} bytes of sample data but only {} are present (truncated file?)",
        group_digits(.declared),
        group_digits(.present)
    )]
    Truncated {
        /// Size in the chunk header (or ds64).
        declared: u64,
        /// Bytes left in the stream after the chunk header.
        present: u64,
    },
    /// Too many chunks before the sample data.
    #[error("more than {max} chunks before the sample data; not a plausible WAV file")]
    TooManyChunks {
        /// The limit.
        max: usize,
    },
    /// No `fmt ` chunk.
    #[error("no fmt chunk")]
    NoFmt,
    /// No `data` chunk.
    #[error("no data chunk")]
    NoData,
    /// The fmt chunk is too short for what it declares.
    #[error("fmt chunk is {bytes} bytes but {what} needs at least {needed}")]
    FmtTooShort {
        /// Its size.
        bytes: u64,
        /// The minimum.
        needed: u64,
        /// What needs it.
        what: &'static str,
    },
    /// A codec other than PCM or IEEE float.
    #[error("unsupported format tag 0x{tag:04X} ({name}); use PCM or IEEE float")]
    UnsupportedFormatTag {
        /// The `wFormatTag` value.
        tag: u16,
        /// The codec's name, or "unknown codec".
        name: &'static str,
    },
    /// An extensible file whose sub-format is not PCM or IEEE float.
    #[error("unsupported WAVE_FORMAT_EXTENSIBLE sub-format {guid} ({name}); use PCM or IEEE float")]
    UnsupportedSubFormat {
        /// The sub-format GUID in registry form.
        guid: String,
        /// Its name, or "unknown".
        name: &'static str,
    },
    /// PCM or float with a sample size this module does not read.
    #[error("{kind} with {bits} bits per sample is not supported; use {allowed}")]
    UnsupportedBits {
        /// "PCM" or "IEEE float".
        kind: &'static str,
        /// Bits per sample in the fmt chunk.
        bits: u16,
        /// The sizes that are supported.
        allowed: &'static str,
    },
    /// `block_align` does not match bits and channels.
    #[error(
        "fmt chunk says {bits} bits but block_align {block_align} for {channels} channels \
         (expected {expected})"
    )]
    BlockAlign {
        /// Bits per sample.
        bits: u16,
        /// Declared bytes per frame.
        block_align: u16,
        /// Channels.
        channels: u16,
        /// `channels × bits / 8`.
        expected: u32,
    },
    /// More valid bits than the container holds.
    #[error("fmt chunk says {valid_bits} valid bits per sample in a {bits}-bit container")]
    ValidBits {
        /// `wValidBitsPerSample`.
        valid_bits: u16,
        /// Container bits.
        bits: u16,
    },
    /// Zero channels (in a file, or given to [`encode`]).
    #[error("zero channels")]
    ZeroChannels,
    /// Sample rate 0 (in a file, or given to [`encode`]).
    #[error("sample rate 0")]
    ZeroSampleRate,
    /// An RF64 file whose data size is in a ds64 chunk that is not there.
    #[error("RF64 file has no ds64 chunk before its data chunk")]
    MissingDs64,
    /// A ds64 chunk too short to hold the sizes.
    #[error("ds64 chunk is {bytes} bytes; it needs at least 28")]
    Ds64TooShort {
        /// Its size.
        bytes: u64,
    },
    /// An RF64 chunk other than `data` whose size lives in the ds64 table.
    #[error("RF64 chunk {id} keeps its size in the ds64 table, which is not supported")]
    Rf64ChunkTable {
        /// The chunk id, escaped.
        id: String,
    },
    /// More frames than this platform can address.
    #[error("{frames} frames do not fit in memory on this platform")]
    TooLong {
        /// Frames in the file.
        frames: u64,
    },
    /// [`encode`]: a frame would exceed the 65 535 bytes `block_align` can describe.
    #[error("{channels} channels of {format} do not fit in a WAV frame (at most 65 535 bytes)")]
    TooManyChannels {
        /// Channels given.
        channels: usize,
        /// Format asked for.
        format: SampleFormat,
    },
    /// [`encode`]: channels of different lengths.
    #[error("channel {channel} has {len} samples but channel 0 has {expected}")]
    ChannelLengths {
        /// The offending channel.
        channel: usize,
        /// Its length.
        len: usize,
        /// Length of channel 0.
        expected: usize,
    },
    /// [`encode`]: NaN or infinity.
    #[error("sample {frame} of channel {channel} is {value}; only finite values can be written")]
    NonFinite {
        /// Channel index.
        channel: usize,
        /// Frame index.
        frame: usize,
        /// The value.
        value: f64,
    },
    /// [`encode`]: sample rate × frame size exceeds the 32-bit byte-rate field.
    #[error(
        "sample rate {sample_rate_hz} Hz with {block_align}-byte frames overflows the byte-rate field"
    )]
    ByteRateOverflow {
        /// Sample rate given.
        sample_rate_hz: u32,
        /// Bytes per frame.
        block_align: u16,
    },
    /// [`encode`]: more sample data than a RIFF file's 32-bit sizes allow.
    #[error(
        "{} bytes of sample data exceed the 4 GiB limit of a RIFF/WAVE file",
        group_digits(.data_bytes)
    )]
    TooLargeForRiff {
        /// Bytes of sample data that were asked for.
        data_bytes: u64,
    },
}

/// Parses the header of a WAV stream, starting at its current position, without reading the
/// samples.
///
/// Offsets in the result are absolute stream positions. The stream is left at an unspecified
/// position.
///
/// # Errors
/// [`WavError::Io`] if the reader fails; otherwise a variant naming what is wrong with the file:
/// not RIFF/WAVE, an unsupported codec or sample size, an inconsistent fmt chunk, zero channels
/// or sample rate, a missing fmt or data chunk, or a chunk declaring more bytes than the stream
/// holds ([`WavError::Truncated`] for the samples).
///
/// # Example
/// ```
/// use avrecon::core::formats::wav::{self, SampleFormat};
/// let bytes = wav::encode(&[vec![0.0; 480], vec![0.5; 480]], 48_000, SampleFormat::I24, false)?;
/// let info = wav::read_info(&mut std::io::Cursor::new(&bytes))?;
/// assert_eq!((info.channels, info.frames, info.format), (2, 480, SampleFormat::I24));
/// assert_eq!(info.duration_s(), 0.01);
/// # Ok::<(), wav::WavError>(())
/// ```
pub fn read_info<R: Read + Seek>(r: &mut R) -> Result<WavInfo, WavError> {
    let start = r.stream_position()?;
    let end = r.seek(SeekFrom::End(0))?.max(start);
    r.seek(SeekFrom::Start(start))?;

    let mut header = [0u8; 12];
    let header_len = (end - start).min(12) as usize;
    let got = header.get_mut(..header_len).unwrap_or_default();
    r.read_exact(got)?;
    let [r0, r1, r2, r3, s0, s1, s2, s3, w0, w1, w2, w3] = header;
    let (riff_id, form) = ([r0, r1, r2, r3], [w0, w1, w2, w3]);
    let riff_size = u32::from_le_bytes([s0, s1, s2, s3]);
    if header_len < 12 || &form != b"WAVE" {
        return Err(not_wav(header.get(..header_len).unwrap_or_default()));
    }
    let rf64 = match &riff_id {
        b"RIFF" => false,
        b"RF64" | b"BW64" => true,
        b"RIFX" => return Err(WavError::BigEndian),
        _ => return Err(not_wav(&header)),
    };

    let mut fmt: Option<Fmt> = None;
    let mut ds64_data_bytes: Option<u64> = None;
    let mut data: Option<(u64, u64)> = None;
    let mut pos = start + 12;
    let mut chunks = 0usize;
    while fmt.is_none() || data.is_none() {
        if end.saturating_sub(pos) < 8 {
            break;
        }
        chunks += 1;
        if chunks > MAX_CHUNKS {
            return Err(WavError::TooManyChunks { max: MAX_CHUNKS });
        }
        r.seek(SeekFrom::Start(pos))?;
        let mut chunk_header = [0u8; 8];
        r.read_exact(&mut chunk_header)?;
        let [i0, i1, i2, i3, z0, z1, z2, z3] = chunk_header;
        let id = [i0, i1, i2, i3];
        let size32 = u32::from_le_bytes([z0, z1, z2, z3]);
        let body = pos + 8;
        let present = end - body;
        let size = match &id {
            b"data" => {
                let declared = if size32 == SIZE_PLACEHOLDER && rf64 {
                    Some(ds64_data_bytes.ok_or(WavError::MissingDs64)?)
                } else if !rf64 && streaming_placeholder(size32, riff_size, start, body) {
                    None
                } else {
                    Some(u64::from(size32))
                };
                let Some(declared) = declared else {
                    data = Some((body, present));
                    break; // the samples run to the end: nothing can follow them
                };
                if declared > present {
                    return Err(WavError::Truncated { declared, present });
                }
                data = Some((body, declared));
                declared
            }
            _ if size32 == SIZE_PLACEHOLDER && rf64 => {
                return Err(WavError::Rf64ChunkTable { id: escape(&id) });
            }
            _ => {
                let declared = u64::from(size32);
                if declared > present {
                    return Err(WavError::ChunkTruncated { id: escape(&id), declared, present });
                }
                match &id {
                    b"fmt " => fmt = Some(read_fmt(r, declared)?),
                    b"ds64" if rf64 => ds64_data_bytes = Some(read_ds64(r, declared)?),
                    _ => {}
                }
                declared
            }
        };
        pos = body.saturating_add(size).saturating_add(size & 1);
    }

    let fmt = fmt.ok_or(WavError::NoFmt)?;
    let (data_offset, data_bytes) = data.ok_or(WavError::NoData)?;
    let bytes_per_frame = u64::from(fmt.block_align);
    let frames = data_bytes / bytes_per_frame;
    Ok(WavInfo {
        format: fmt.format,
        valid_bits: fmt.valid_bits,
        channels: fmt.channels,
        sample_rate_hz: fmt.sample_rate_hz,
        frames,
        extensible: fmt.channel_mask.is_some(),
        channel_mask: fmt.channel_mask,
        data_offset,
        data_bytes: frames * bytes_per_frame,
    })
}

/// Decodes a whole WAV file held in memory.
///
/// # Errors
/// Everything [`read_info`] refuses; [`WavError::TooLong`] if the samples do not fit in memory.
///
/// # Example
/// ```
/// use avrecon::core::formats::wav::{self, SampleFormat};
/// let mic = vec![0.0, 0.25, -0.5, 1.0];
/// let bytes = wav::encode(&[mic.clone()], 16_000, SampleFormat::F64, true)?;
/// let wav = wav::decode(&bytes)?;
/// assert_eq!(wav.channels, vec![mic]);
/// assert!(wav.info.extensible);
/// # Ok::<(), wav::WavError>(())
/// ```
pub fn decode(bytes: &[u8]) -> Result<Wav, WavError> {
    let info = read_info(&mut Cursor::new(bytes))?;
    let samples = usize::try_from(info.data_offset)
        .ok()
        .zip(usize::try_from(info.data_bytes).ok())
        .and_then(|(offset, len)| bytes.get(offset..offset.checked_add(len)?))
        .ok_or(WavError::TooLong { frames: info.frames })?;
    let mut channels = empty_channels(&info)?;
    deinterleave(samples, info.format, &mut channels);
    Ok(Wav { info, channels })
}

/// Decodes a whole WAV stream, starting at its current position, reading the samples in blocks
/// so that only the decoded samples are held in memory.
///
/// # Errors
/// Everything [`read_info`] refuses; [`WavError::TooLong`] if the samples do not fit in memory;
/// [`WavError::Io`] if the reader fails (or the stream shrinks while being read).
///
/// # Example
/// ```
/// use avrecon::core::formats::wav::{self, SampleFormat};
/// let mics = vec![vec![0.5; 1000], vec![-0.25; 1000], vec![0.0; 1000]];
/// let bytes = wav::encode(&mics, 48_000, SampleFormat::I32, true)?;
/// let wav = wav::read(&mut std::io::Cursor::new(bytes))?;
/// assert_eq!(wav.channels, mics);
/// # Ok::<(), wav::WavError>(())
/// ```
pub fn read<R: Read + Seek>(r: &mut R) -> Result<Wav, WavError> {
    let info = read_info(r)?;
    let mut channels = empty_channels(&info)?;
    let bytes_per_frame = u64::from(info.bytes_per_frame()).max(1);
    let block_bytes = (READ_BLOCK_BYTES / bytes_per_frame).max(1) * bytes_per_frame;
    let mut buffer = vec![0u8; block_bytes.min(info.data_bytes) as usize];
    r.seek(SeekFrom::Start(info.data_offset))?;
    let mut left = info.data_bytes;
    while left > 0 {
        let n = left.min(buffer.len() as u64) as usize;
        let block = buffer.get_mut(..n).unwrap_or_default();
        r.read_exact(block)?;
        deinterleave(block, info.format, &mut channels);
        left -= n as u64;
    }
    Ok(Wav { info, channels })
}

/// Encodes equally long channels as a WAV file.
///
/// PCM samples are scaled by 2^(bits-1) (U8 offset by 128), rounded to nearest and clipped to
/// the format's range, so +1.0 becomes the largest code; floats are stored as given (F32 rounds
/// to nearest). `extensible` selects `WAVE_FORMAT_EXTENSIBLE` (with channel mask front-centre
/// for mono, front-left|right for stereo, else 0 = no speaker assignment) over the plain
/// header; [`extensible_recommended`] gives Microsoft's rule for choosing. Float files carry a
/// `fact` chunk, as the format requires.
///
/// # Errors
/// [`WavError::ZeroChannels`], [`WavError::ZeroSampleRate`], [`WavError::ChannelLengths`],
/// [`WavError::NonFinite`] for NaN or infinite samples, [`WavError::TooManyChannels`],
/// [`WavError::ByteRateOverflow`] and [`WavError::TooLargeForRiff`] when the header fields
/// cannot hold the sizes.
///
/// # Example
/// ```
/// use avrecon::core::formats::wav::{self, SampleFormat};
/// let bytes = wav::encode(&[vec![0.0, 1.0, -1.0]], 8_000, SampleFormat::I16, false)?;
/// assert_eq!(bytes.len(), 44 + 6);
/// assert_eq!(&bytes[44..], &[0x00, 0x00, 0xFF, 0x7F, 0x00, 0x80]);
/// # Ok::<(), wav::WavError>(())
/// ```
pub fn encode(
    channels: &[Vec<f64>],
    sample_rate_hz: u32,
    format: SampleFormat,
    extensible: bool,
) -> Result<Vec<u8>, WavError> {
    let too_many = || WavError::TooManyChannels { channels: channels.len(), format };
    let n_channels = u16::try_from(channels.len()).map_err(|_| too_many())?;
    if n_channels == 0 {
        return Err(WavError::ZeroChannels);
    }
    if sample_rate_hz == 0 {
        return Err(WavError::ZeroSampleRate);
    }
    let frames = channels.first().map_or(0, Vec::len);
    if let Some((channel, c)) = channels.iter().enumerate().find(|(_, c)| c.len() != frames) {
        return Err(WavError::ChannelLengths { channel, len: c.len(), expected: frames });
    }
    let block_align =
        u16::try_from(u32::from(n_channels) * u32::from(format.bytes())).map_err(|_| too_many())?;
    let byte_rate = sample_rate_hz
        .checked_mul(u32::from(block_align))
        .ok_or(WavError::ByteRateOverflow { sample_rate_hz, block_align })?;

    let data_bytes = (frames as u64).saturating_mul(u64::from(block_align));
    let fmt_bytes: u32 = match (extensible, format.is_float()) {
        (true, _) => FMT_EXTENSIBLE_BYTES as u32,
        (false, true) => 18,
        (false, false) => 16,
    };
    let fact_chunk_bytes: u32 = if format.is_float() { 12 } else { 0 };
    let too_large = WavError::TooLargeForRiff { data_bytes };
    let data_bytes32 = u32::try_from(data_bytes).map_err(|_| too_large)?;
    let riff_size = (4 + 8 + fmt_bytes + fact_chunk_bytes + 8)
        .checked_add(data_bytes32)
        .and_then(|s| s.checked_add(data_bytes32 & 1))
        .ok_or(WavError::TooLargeForRiff { data_bytes })?;

    let mut out = Vec::with_capacity(riff_size as usize + 8);
    out.extend_from_slice(b"RIFF");
    put_u32(&mut out, riff_size);
    out.extend_from_slice(b"WAVEfmt ");
    put_u32(&mut out, fmt_bytes);
    put_u16(&mut out, if extensible { TAG_EXTENSIBLE } else { format.tag() });
    put_u16(&mut out, n_channels);
    put_u32(&mut out, sample_rate_hz);
    put_u32(&mut out, byte_rate);
    put_u16(&mut out, block_align);
    put_u16(&mut out, format.bits());
    if extensible {
        put_u16(&mut out, 22); // cbSize: the extension below
        put_u16(&mut out, format.bits()); // wValidBitsPerSample
        put_u32(&mut out, default_channel_mask(n_channels));
        put_u16(&mut out, format.tag());
        out.extend_from_slice(&SUBTYPE_TAIL);
    } else if format.is_float() {
        put_u16(&mut out, 0); // cbSize
    }
    if format.is_float() {
        out.extend_from_slice(b"fact");
        put_u32(&mut out, 4);
        put_u32(&mut out, frames as u32); // frames ≤ data bytes, which fit in u32
    }
    out.extend_from_slice(b"data");
    put_u32(&mut out, data_bytes32);
    match format {
        SampleFormat::U8 => {
            interleave(&mut out, channels, |x| [(quantise(x, 128.0, -128.0, 127.0) + 128.0) as u8])
        }
        SampleFormat::I16 => interleave(&mut out, channels, |x| {
            (quantise(x, 32_768.0, -32_768.0, 32_767.0) as i16).to_le_bytes()
        }),
        SampleFormat::I24 => interleave(&mut out, channels, |x| {
            let [b0, b1, b2, _] =
                (quantise(x, 8_388_608.0, -8_388_608.0, 8_388_607.0) as i32).to_le_bytes();
            [b0, b1, b2]
        }),
        SampleFormat::I32 => interleave(&mut out, channels, |x| {
            (quantise(x, 2_147_483_648.0, -2_147_483_648.0, 2_147_483_647.0) as i32).to_le_bytes()
        }),
        SampleFormat::F32 => interleave(&mut out, channels, |x| (x as f32).to_le_bytes()),
        SampleFormat::F64 => interleave(&mut out, channels, f64::to_le_bytes),
    }?;
    if data_bytes32 & 1 == 1 {
        out.push(0); // pad byte of an odd-sized chunk
    }
    Ok(out)
}

/// Whether Microsoft's rule asks for `WAVE_FORMAT_EXTENSIBLE`: more than two channels, or PCM
/// with more than 16 bits per sample.
pub fn extensible_recommended(channels: usize, format: SampleFormat) -> bool {
    channels > 2 || (!format.is_float() && format.bits() > 16)
}

/// The parts of a fmt chunk that matter, validated.
struct Fmt {
    format: SampleFormat,
    valid_bits: u16,
    channels: u16,
    sample_rate_hz: u32,
    block_align: u16,
    /// `Some` iff the chunk is `WAVE_FORMAT_EXTENSIBLE`.
    channel_mask: Option<u32>,
}

/// Reads and validates a fmt chunk body of `size` bytes (already checked to be present).
fn read_fmt<R: Read>(r: &mut R, size: u64) -> Result<Fmt, WavError> {
    if size < 16 {
        return Err(WavError::FmtTooShort { bytes: size, needed: 16, what: "a WAV fmt chunk" });
    }
    let mut b = [0u8; FMT_EXTENSIBLE_BYTES];
    let n = size.min(FMT_EXTENSIBLE_BYTES as u64) as usize;
    r.read_exact(b.get_mut(..n).unwrap_or_default())?;
    let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
    let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let (tag, channels, sample_rate_hz) = (u16_at(0), u16_at(2), u32_at(4));
    let (block_align, bits) = (u16_at(12), u16_at(14));

    let (format, valid_bits, channel_mask) = if tag == TAG_EXTENSIBLE {
        if size < FMT_EXTENSIBLE_BYTES as u64 {
            return Err(WavError::FmtTooShort {
                bytes: size,
                needed: FMT_EXTENSIBLE_BYTES as u64,
                what: "WAVE_FORMAT_EXTENSIBLE",
            });
        }
        let guid: [u8; 16] = std::array::from_fn(|i| b[24 + i]);
        let [s0, s1, tail @ ..] = guid;
        let sub_tag = u16::from_le_bytes([s0, s1]);
        if tail != SUBTYPE_TAIL || !matches!(sub_tag, TAG_PCM | TAG_IEEE_FLOAT) {
            let name = match tail {
                SUBTYPE_TAIL => tag_name(sub_tag),
                AMBISONIC_TAIL => "ambisonic B-format",
                _ => "unknown",
            };
            return Err(WavError::UnsupportedSubFormat { guid: guid_string(&guid), name });
        }
        let valid_bits = match u16_at(18) {
            0 => bits, // some writers leave it unset
            v => v,
        };
        (SampleFormat::from_tag(sub_tag, bits)?, valid_bits, Some(u32_at(20)))
    } else {
        (SampleFormat::from_tag(tag, bits)?, bits, None)
    };

    if channels == 0 {
        return Err(WavError::ZeroChannels);
    }
    if sample_rate_hz == 0 {
        return Err(WavError::ZeroSampleRate);
    }
    let expected = u32::from(channels) * u32::from(format.bytes());
    if u32::from(block_align) != expected {
        return Err(WavError::BlockAlign { bits, block_align, channels, expected });
    }
    if valid_bits > bits {
        return Err(WavError::ValidBits { valid_bits, bits });
    }
    Ok(Fmt { format, valid_bits, channels, sample_rate_hz, block_align, channel_mask })
}

/// Reads a ds64 chunk body of `size` bytes (already checked to be present) and returns the
/// 64-bit data size.
fn read_ds64<R: Read>(r: &mut R, size: u64) -> Result<u64, WavError> {
    if size < 28 {
        return Err(WavError::Ds64TooShort { bytes: size });
    }
    // riff size (u64), data size (u64), sample count (u64), table length (u32), table
    let mut b = [0u8; 16];
    r.read_exact(&mut b)?;
    let [_, _, _, _, _, _, _, _, data @ ..] = b;
    Ok(u64::from_le_bytes(data))
}

/// Whether a plain-RIFF data size means "unknown, to the end of the stream": `0xFFFFFFFF`, or 0
/// when the RIFF size is a placeholder too (0, `0xFFFFFFFF`, or ending before the samples start).
fn streaming_placeholder(data_size: u32, riff_size: u32, start: u64, body: u64) -> bool {
    data_size == SIZE_PLACEHOLDER
        || (data_size == 0
            && (riff_size == 0
                || riff_size == SIZE_PLACEHOLDER
                || start + 8 + u64::from(riff_size) <= body))
}

/// One empty vector per channel with room for all frames, or an error instead of an abort.
fn empty_channels(info: &WavInfo) -> Result<Vec<Vec<f64>>, WavError> {
    let too_long = || WavError::TooLong { frames: info.frames };
    let frames = usize::try_from(info.frames).map_err(|_| too_long())?;
    let mut channels = Vec::new();
    channels.try_reserve_exact(usize::from(info.channels)).map_err(|_| too_long())?;
    for _ in 0..info.channels {
        let mut channel = Vec::new();
        channel.try_reserve_exact(frames).map_err(|_| too_long())?;
        channels.push(channel);
    }
    Ok(channels)
}

/// Appends the whole frames in `data` to `channels`, scaled to f64.
fn deinterleave(data: &[u8], format: SampleFormat, channels: &mut [Vec<f64>]) {
    const U8_SCALE: f64 = 1.0 / 128.0;
    const I16_SCALE: f64 = 1.0 / 32_768.0;
    const I32_SCALE: f64 = 1.0 / 2_147_483_648.0;
    match format {
        SampleFormat::U8 => push_samples(data, channels, |[b]| (f64::from(b) - 128.0) * U8_SCALE),
        SampleFormat::I16 => {
            push_samples(data, channels, |b| f64::from(i16::from_le_bytes(b)) * I16_SCALE)
        }
        // A 24-bit sample shifted into the top of an i32 scales like a 32-bit one.
        SampleFormat::I24 => push_samples(data, channels, |[b0, b1, b2]| {
            f64::from(i32::from_le_bytes([0, b0, b1, b2])) * I32_SCALE
        }),
        SampleFormat::I32 => {
            push_samples(data, channels, |b| f64::from(i32::from_le_bytes(b)) * I32_SCALE)
        }
        SampleFormat::F32 => push_samples(data, channels, |b| f64::from(f32::from_le_bytes(b))),
        SampleFormat::F64 => push_samples(data, channels, f64::from_le_bytes),
    }
}

fn push_samples<const N: usize>(
    data: &[u8],
    channels: &mut [Vec<f64>],
    sample: impl Fn([u8; N]) -> f64,
) {
    let (samples, _partial) = data.as_chunks::<N>();
    match channels {
        [] => {}
        [only] => only.extend(samples.iter().map(|&s| sample(s))),
        _ => {
            for frame in samples.chunks_exact(channels.len()) {
                for (channel, &s) in channels.iter_mut().zip(frame) {
                    channel.push(sample(s));
                }
            }
        }
    }
}

/// Appends the samples of equally long `channels`, frame by frame, as `sample` encodes them.
fn interleave<const N: usize>(
    out: &mut Vec<u8>,
    channels: &[Vec<f64>],
    sample: impl Fn(f64) -> [u8; N],
) -> Result<(), WavError> {
    let mut readers: Vec<_> = channels.iter().map(|c| c.iter()).collect();
    let frames = channels.first().map_or(0, Vec::len);
    for frame in 0..frames {
        for (channel, reader) in readers.iter_mut().enumerate() {
            let Some(&value) = reader.next() else { continue };
            if !value.is_finite() {
                return Err(WavError::NonFinite { channel, frame, value });
            }
            out.extend_from_slice(&sample(value));
        }
    }
    Ok(())
}

/// `x` scaled, rounded to nearest (ties away from zero) and clipped to `[min, max]`.
fn quantise(x: f64, scale: f64, min: f64, max: f64) -> f64 {
    (x * scale).round().clamp(min, max)
}

fn default_channel_mask(channels: u16) -> u32 {
    match channels {
        1 => 0x4, // SPEAKER_FRONT_CENTER
        2 => 0x3, // SPEAKER_FRONT_LEFT | SPEAKER_FRONT_RIGHT
        _ => 0,
    }
}

fn put_u16(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// The error for bytes that are not RIFF/WAVE, with a guess at what they are.
fn not_wav(start: &[u8]) -> WavError {
    let hint = match start {
        [] => "; the input is empty",
        [b'f', b'L', b'a', b'C', ..] => "; it looks like FLAC, export it as WAV",
        [b'O', b'g', b'g', b'S', ..] => "; it looks like Ogg, export it as WAV",
        [b'I', b'D', b'3', ..] | [0xFF, 0xFB | 0xF3 | 0xF2, ..] => {
            "; it looks like MP3, export it as WAV"
        }
        [b'F', b'O', b'R', b'M', ..] => "; it looks like AIFF, export it as WAV",
        [b'R', b'I', b'F', b'F', _, _, _, _, _, _, _, _] => "; a RIFF file, but not of type WAVE",
        [b'R', b'I', b'F', b'F' | b'X', ..] | [b'R' | b'B', b'F' | b'W', b'6', b'4', ..]
            if start.len() < 12 =>
        {
            "; too short for a WAV header"
        }
        _ => "",
    };
    WavError::NotWav { start: escape(start), hint }
}

fn escape(bytes: &[u8]) -> String {
    bytes.escape_ascii().to_string()
}

/// A GUID in registry form, e.g. `{00000001-0000-0010-8000-00AA00389B71}`.
fn guid_string(g: &[u8; 16]) -> String {
    let [a0, a1, a2, a3, b0, b1, c0, c1, rest @ ..] = *g;
    let tail: String = rest.iter().map(|b| format!("{b:02X}")).collect();
    format!(
        "{{{:08X}-{:04X}-{:04X}-{}-{}}}",
        u32::from_le_bytes([a0, a1, a2, a3]),
        u16::from_le_bytes([b0, b1]),
        u16::from_le_bytes([c0, c1]),
        tail.get(..4).unwrap_or_default(),
        tail.get(4..).unwrap_or_default(),
    )
}

/// Names of format tags labs are likely to meet.
fn tag_name(tag: u16) -> &'static str {
    match tag {
        0x0000 => "unknown",
        0x0001 => "PCM",
        0x0002 => "ADPCM",
        0x0003 => "IEEE float",
        0x0006 => "A-law",
        0x0007 => "µ-law",
        0x0011 => "IMA ADPCM",
        0x0031 => "GSM 6.10",
        0x0050 => "MPEG",
        0x0055 => "MP3",
        0x00FF => "AAC",
        0x0160..=0x0163 => "Windows Media Audio",
        0x2000 => "AC-3",
        0xF1AC => "FLAC",
        TAG_EXTENSIBLE => "nested WAVE_FORMAT_EXTENSIBLE",
        _ => "unknown codec",
    }
}

/// `1234567` as `"1 234 567"`.
fn group_digits(n: &u64) -> String {
    let digits = n.to_string();
    let mut out = String::with_capacity(digits.len() + digits.len() / 3);
    for (i, d) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(d);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    type TestResult = Result<(), WavError>;

    /// A chunk with its header and pad byte.
    fn chunk(id: &[u8; 4], body: &[u8]) -> Vec<u8> {
        let mut out = id.to_vec();
        out.extend_from_slice(&(body.len() as u32).to_le_bytes());
        out.extend_from_slice(body);
        if body.len() % 2 == 1 {
            out.push(0);
        }
        out
    }

    /// A RIFF/WAVE file of these chunks with a correct RIFF size.
    fn riff(chunks: &[Vec<u8>]) -> Vec<u8> {
        let body: Vec<u8> = chunks.concat();
        let mut out = b"RIFF".to_vec();
        out.extend_from_slice(&(body.len() as u32 + 4).to_le_bytes());
        out.extend_from_slice(b"WAVE");
        out.extend_from_slice(&body);
        out
    }

    /// A 16-byte fmt body.
    fn fmt_body(tag: u16, channels: u16, rate: u32, block_align: u16, bits: u16) -> Vec<u8> {
        let mut b = Vec::new();
        put_u16(&mut b, tag);
        put_u16(&mut b, channels);
        put_u32(&mut b, rate);
        put_u32(&mut b, rate * u32::from(block_align));
        put_u16(&mut b, block_align);
        put_u16(&mut b, bits);
        b
    }

    /// A 40-byte extensible fmt body with the given sub-format GUID.
    fn fmt_ext_body(channels: u16, bits: u16, valid_bits: u16, guid: [u8; 16]) -> Vec<u8> {
        let mut b = fmt_body(TAG_EXTENSIBLE, channels, 48_000, channels * bits / 8, bits);
        put_u16(&mut b, 22);
        put_u16(&mut b, valid_bits);
        put_u32(&mut b, 0);
        b.extend_from_slice(&guid);
        b
    }

    fn subtype_guid(tag: u16) -> [u8; 16] {
        let mut g = [0u8; 16];
        g[..2].copy_from_slice(&tag.to_le_bytes());
        g[2..].copy_from_slice(&SUBTYPE_TAIL);
        g
    }

    fn pcm16_mono(samples: &[i16]) -> Vec<u8> {
        samples.iter().flat_map(|s| s.to_le_bytes()).collect()
    }

    /// Values every format stores exactly: multiples of 2^-7 in [-1, 1 - 2^-7].
    fn exact_values(channel: usize) -> Vec<f64> {
        let sign = if channel.is_multiple_of(2) { 1.0 } else { -1.0 };
        [-128, -127, -64, -1, 0, 1, 3, 64, 127, channel as i32]
            .iter()
            .map(|&k| (sign * f64::from(k) / 128.0).clamp(-1.0, 127.0 / 128.0))
            .collect()
    }

    /// Deterministic pseudo-random values in [-1, 1) (64-bit LCG, top 53 bits).
    fn noise(seed: u64, n: usize) -> Vec<f64> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    fn header_bytes(format: SampleFormat, extensible: bool) -> u64 {
        12 + 8
            + match (extensible, format.is_float()) {
                (true, _) => 40,
                (false, true) => 18,
                (false, false) => 16,
            }
            + if format.is_float() { 12 } else { 0 }
            + 8
    }

    #[test]
    fn every_format_round_trips_exactly_plain_and_extensible() -> TestResult {
        for format in SampleFormat::ALL {
            for extensible in [false, true] {
                for n_channels in [1usize, 2, 3] {
                    let input: Vec<Vec<f64>> = (0..n_channels).map(exact_values).collect();
                    let frames = input[0].len();
                    let bytes = encode(&input, 44_100, format, extensible)?;
                    let wav = decode(&bytes)?;
                    let block = n_channels as u64 * u64::from(format.bytes());
                    let data_bytes = frames as u64 * block;
                    let expected_info = WavInfo {
                        format,
                        valid_bits: format.bits(),
                        channels: n_channels as u16,
                        sample_rate_hz: 44_100,
                        frames: frames as u64,
                        extensible,
                        channel_mask: extensible.then_some(match n_channels {
                            1 => 4,
                            2 => 3,
                            _ => 0,
                        }),
                        data_offset: header_bytes(format, extensible),
                        data_bytes,
                    };
                    let case = format!("{format} extensible={extensible} channels={n_channels}");
                    assert_eq!(wav.info, expected_info, "{case}");
                    assert_eq!(wav.channels, input, "{case}");
                    let padded = data_bytes + data_bytes % 2;
                    assert_eq!(bytes.len() as u64, header_bytes(format, extensible) + padded);
                    let riff_size = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
                    assert_eq!(u64::from(riff_size) + 8, bytes.len() as u64, "{case}");
                    assert_eq!(read(&mut Cursor::new(&bytes))?, wav, "{case}");
                }
            }
        }
        Ok(())
    }

    #[test]
    fn arbitrary_values_round_trip_within_half_an_lsb_below_clipping() -> TestResult {
        let input = vec![noise(1, 2000), noise(2, 2000)];
        for format in SampleFormat::ALL {
            let wav = decode(&encode(&input, 48_000, format, false)?)?;
            assert_eq!(wav.channels.len(), 2);
            for (got, want) in wav.channels.iter().zip(&input) {
                assert_eq!(got.len(), want.len(), "{format}");
                for (&g, &w) in got.iter().zip(want) {
                    let tolerance = match format {
                        SampleFormat::F32 => w.abs() * f64::from(f32::EPSILON),
                        SampleFormat::F64 => 0.0,
                        _ => {
                            // Half an LSB, except just below +1 where the top code clips.
                            let lsb = 1.0 / f64::from(1u32 << (format.bits() - 1));
                            if w > 1.0 - lsb { lsb } else { 0.5 * lsb + 1e-15 }
                        }
                    };
                    assert!((g - w).abs() <= tolerance, "{format}: {g} vs {w}");
                }
            }
        }
        Ok(())
    }

    #[test]
    fn pcm16_header_matches_the_specification_byte_for_byte() -> TestResult {
        let bytes = encode(&[vec![0.5, -1.0], vec![-0.5, 1.0]], 8_000, SampleFormat::I16, false)?;
        let expected: Vec<u8> = [
            &b"RIFF"[..],
            &44u32.to_le_bytes(), // 4 + 24 + 8 + 8 data bytes
            b"WAVEfmt ",
            &16u32.to_le_bytes(),
            &1u16.to_le_bytes(), // PCM
            &2u16.to_le_bytes(),
            &8_000u32.to_le_bytes(),
            &32_000u32.to_le_bytes(), // byte rate
            &4u16.to_le_bytes(),      // block align
            &16u16.to_le_bytes(),
            b"data",
            &8u32.to_le_bytes(),
            &[0x00, 0x40, 0x00, 0xC0, 0x00, 0x80, 0xFF, 0x7F],
        ]
        .concat();
        assert_eq!(bytes, expected);
        Ok(())
    }

    #[test]
    fn extensible_float_header_carries_guid_mask_and_fact() -> TestResult {
        let bytes = encode(&[vec![0.25; 3], vec![0.5; 3]], 48_000, SampleFormat::F32, true)?;
        assert_eq!(&bytes[12..20], b"fmt \x28\x00\x00\x00");
        assert_eq!(&bytes[20..22], &[0xFE, 0xFF]);
        assert_eq!(&bytes[36..40], &[22, 0, 32, 0]); // cbSize, valid bits
        assert_eq!(&bytes[40..44], &3u32.to_le_bytes());
        assert_eq!(&bytes[44..46], &[3, 0]);
        assert_eq!(&bytes[46..60], &SUBTYPE_TAIL);
        assert_eq!(&bytes[60..72], b"fact\x04\x00\x00\x00\x03\x00\x00\x00");
        assert_eq!(&bytes[72..80], b"data\x18\x00\x00\x00");
        assert_eq!(&bytes[80..84], &0.25f32.to_le_bytes());
        Ok(())
    }

    #[test]
    fn hand_built_files_decode_to_the_documented_scale() -> TestResult {
        let i24 = riff(&[
            chunk(b"fmt ", &fmt_body(1, 2, 48_000, 6, 24)),
            chunk(b"data", &[0x00, 0x00, 0x80, 0xFF, 0xFF, 0x7F, 0x00, 0x00, 0x00, 0x01, 0, 0]),
        ]);
        let wav = decode(&i24)?;
        assert_eq!(
            wav.channels,
            vec![vec![-1.0, 0.0], vec![8_388_607.0 / 8_388_608.0, 1.0 / 8_388_608.0]]
        );

        let u8_file =
            riff(&[chunk(b"fmt ", &fmt_body(1, 1, 8_000, 1, 8)), chunk(b"data", &[0, 128, 255])]);
        assert_eq!(decode(&u8_file)?.channels, vec![vec![-1.0, 0.0, 127.0 / 128.0]]);

        let i32_file = riff(&[
            chunk(b"fmt ", &fmt_body(1, 1, 8_000, 4, 32)),
            chunk(b"data", &[&i32::MIN.to_le_bytes()[..], &i32::MAX.to_le_bytes()].concat()),
        ]);
        assert_eq!(
            decode(&i32_file)?.channels,
            vec![vec![-1.0, f64::from(i32::MAX) / 2_147_483_648.0]]
        );

        let mut f64_fmt = fmt_body(3, 1, 8_000, 8, 64);
        put_u16(&mut f64_fmt, 0);
        let f64_file = riff(&[chunk(b"fmt ", &f64_fmt), chunk(b"data", &(-2.5f64).to_le_bytes())]);
        assert_eq!(decode(&f64_file)?.channels, vec![vec![-2.5]], "floats are kept as stored");
        Ok(())
    }

    #[test]
    fn pcm_encoding_rounds_to_nearest_and_clips() -> TestResult {
        let input = vec![vec![1.5, -2.0, 1.0, 0.3, -0.3, 0.5 / 32_768.0, -1.0]];
        let bytes = encode(&input, 8_000, SampleFormat::I16, false)?;
        let codes: Vec<i16> =
            bytes[44..].chunks_exact(2).map(|b| i16::from_le_bytes([b[0], b[1]])).collect();
        assert_eq!(codes, vec![32_767, -32_768, 32_767, 9_830, -9_830, 1, -32_768]);

        let bytes = encode(&[vec![1.0, -1.0, 0.0, -3.0]], 8_000, SampleFormat::U8, false)?;
        assert_eq!(&bytes[44..48], &[255, 0, 128, 0]);

        let bytes = encode(&[vec![1.0, -1.0]], 8_000, SampleFormat::I24, false)?;
        assert_eq!(&bytes[44..50], &[0xFF, 0xFF, 0x7F, 0x00, 0x00, 0x80]);
        Ok(())
    }

    #[test]
    fn odd_sized_chunks_before_data_are_skipped_with_their_pad_byte() -> TestResult {
        let file = riff(&[
            chunk(b"fmt ", &fmt_body(1, 1, 16_000, 2, 16)),
            chunk(b"LIST", b"INFOx"), // 5 bytes + pad
            chunk(b"JUNK", &[0; 7]),
            chunk(b"bext", &[1; 3]),
            chunk(b"data", &pcm16_mono(&[1, 2, -1])),
        ]);
        let wav = decode(&file)?;
        assert_eq!(wav.info.data_offset, 12 + 24 + 14 + 16 + 12 + 8);
        assert_eq!(wav.channels, vec![vec![1.0 / 32_768.0, 2.0 / 32_768.0, -1.0 / 32_768.0]]);
        Ok(())
    }

    #[test]
    fn odd_sized_data_is_padded_and_chunks_after_it_are_ignored() -> TestResult {
        let mut bytes = encode(&[vec![0.5, 0.0, -0.5]], 8_000, SampleFormat::U8, false)?;
        assert_eq!(bytes.len(), 44 + 3 + 1);
        assert_eq!(bytes[47], 0, "pad byte");
        bytes.extend_from_slice(&chunk(b"LIST", b"INFO"));
        let riff_size = bytes.len() as u32 - 8;
        bytes[4..8].copy_from_slice(&riff_size.to_le_bytes());
        assert_eq!(decode(&bytes)?.channels, vec![vec![0.5, 0.0, -0.5]]);
        Ok(())
    }

    #[test]
    fn fmt_after_data_is_found() -> TestResult {
        let file = riff(&[
            chunk(b"data", &pcm16_mono(&[100, -100])),
            chunk(b"fmt ", &fmt_body(1, 1, 16_000, 2, 16)),
        ]);
        let wav = decode(&file)?;
        assert_eq!(wav.info.data_offset, 20);
        assert_eq!(wav.channels, vec![vec![100.0 / 32_768.0, -100.0 / 32_768.0]]);
        Ok(())
    }

    #[test]
    fn truncated_files_are_refused_naming_both_sizes() -> TestResult {
        let bytes = encode(&[vec![0.1; 1000]], 8_000, SampleFormat::I16, false)?;
        let cut = &bytes[..44 + 500];
        for result in [read_info(&mut Cursor::new(cut)).map(|_| ()), decode(cut).map(|_| ())] {
            let err = result.expect_err("truncated file must be refused");
            assert!(matches!(err, WavError::Truncated { declared: 2000, present: 500 }), "{err}");
            assert_eq!(
                err.to_string(),
                "declares 2 000 bytes of sample data but only 500 are present (truncated file?)"
            );
        }
        assert!(matches!(
            read(&mut Cursor::new(cut)),
            Err(WavError::Truncated { declared: 2000, present: 500 })
        ));

        let err = decode(&bytes[..30]).expect_err("cut inside fmt");
        assert!(
            matches!(&err, WavError::ChunkTruncated { id, declared: 16, present: 10 } if id == "fmt "),
            "{err}"
        );
        assert!(matches!(decode(&bytes[..40]), Err(WavError::NoData)));
        assert!(matches!(decode(&bytes[..36]), Err(WavError::NoData)));
        assert!(matches!(decode(&bytes[..12]), Err(WavError::NoFmt)));
        Ok(())
    }

    #[test]
    fn every_prefix_of_a_file_is_refused_without_panicking() -> TestResult {
        let bytes = {
            let mut b = encode(&[noise(3, 40), noise(4, 40)], 8_000, SampleFormat::I24, true)?;
            let list = chunk(b"LIST", b"INFOabc");
            b.splice(12..12, list); // before fmt
            let riff_size = b.len() as u32 - 8;
            b[4..8].copy_from_slice(&riff_size.to_le_bytes());
            b
        };
        assert_eq!(decode(&bytes)?.info.frames, 40);
        for len in 0..bytes.len() {
            assert!(decode(&bytes[..len]).is_err(), "prefix of {len} bytes");
            assert!(read(&mut Cursor::new(&bytes[..len])).is_err(), "prefix of {len} bytes");
        }
        Ok(())
    }

    #[test]
    fn corrupted_bytes_never_panic_and_results_stay_consistent() -> TestResult {
        let original = encode(&[noise(5, 64), noise(6, 64)], 8_000, SampleFormat::I16, true)?;
        let mut rng = noise(7, 3 * 3000).into_iter().map(|x| ((x + 1.0) * 1e6) as usize);
        let (mut accepted, mut refused) = (0, 0);
        for _ in 0..3000 {
            let mut bytes = original.clone();
            let (at, value, flips) = (
                rng.next().unwrap_or(0) % 72,
                rng.next().unwrap_or(0) as u8,
                rng.next().unwrap_or(0) % 3 + 1,
            );
            for k in 0..flips {
                bytes[(at + 7 * k) % 72] ^= value | 1;
            }
            match decode(&bytes) {
                Ok(wav) => {
                    accepted += 1;
                    assert_eq!(wav.channels.len(), usize::from(wav.info.channels));
                    assert!(wav.channels.iter().all(|c| c.len() as u64 == wav.info.frames));
                    assert!(wav.info.data_offset + wav.info.data_bytes <= bytes.len() as u64);
                }
                Err(_) => refused += 1,
            }
        }
        assert!(accepted > 0 && refused > 0, "accepted {accepted}, refused {refused}");
        Ok(())
    }

    #[test]
    fn inconsistent_fmt_chunks_are_refused() {
        let data = chunk(b"data", &[0; 12]);
        let with_fmt = |fmt: Vec<u8>| decode(&riff(&[chunk(b"fmt ", &fmt), data.clone()]));

        let err = with_fmt(fmt_body(1, 2, 48_000, 5, 24)).expect_err("block align");
        assert!(matches!(err, WavError::BlockAlign { expected: 6, .. }));
        assert_eq!(
            err.to_string(),
            "fmt chunk says 24 bits but block_align 5 for 2 channels (expected 6)"
        );
        let err = with_fmt(fmt_body(1, 1, 48_000, 2, 12)).expect_err("12-bit PCM");
        assert_eq!(
            err.to_string(),
            "PCM with 12 bits per sample is not supported; use 8, 16, 24 or 32"
        );
        let err = with_fmt(fmt_body(3, 1, 48_000, 2, 16)).expect_err("half floats");
        assert!(matches!(err, WavError::UnsupportedBits { kind: "IEEE float", bits: 16, .. }));
        assert!(matches!(with_fmt(fmt_body(1, 0, 48_000, 0, 16)), Err(WavError::ZeroChannels)));
        assert!(matches!(with_fmt(fmt_body(1, 1, 0, 2, 16)), Err(WavError::ZeroSampleRate)));
        let err = with_fmt(fmt_body(1, 1, 48_000, 2, 16)[..14].to_vec()).expect_err("short");
        assert!(matches!(err, WavError::FmtTooShort { bytes: 14, needed: 16, .. }));
        let err = with_fmt(fmt_body(TAG_EXTENSIBLE, 1, 48_000, 2, 16)).expect_err("short ext");
        assert!(matches!(err, WavError::FmtTooShort { bytes: 16, needed: 40, .. }));
        let err = with_fmt(fmt_ext_body(1, 16, 20, subtype_guid(1))).expect_err("valid bits");
        assert!(matches!(err, WavError::ValidBits { valid_bits: 20, bits: 16 }));
        let err = with_fmt(fmt_body(1, u16::MAX, 48_000, u16::MAX, 16)).expect_err("channels");
        assert!(matches!(err, WavError::BlockAlign { expected: 131_070, .. }));
    }

    #[test]
    fn extensible_valid_bits_below_the_container_are_accepted() -> TestResult {
        let file = riff(&[
            chunk(b"fmt ", &fmt_ext_body(1, 24, 20, subtype_guid(1))),
            chunk(b"data", &[0x00, 0x00, 0x40]),
        ]);
        let wav = decode(&file)?;
        assert_eq!((wav.info.valid_bits, wav.info.format), (20, SampleFormat::I24));
        assert_eq!(wav.channels, vec![vec![0.5]]);
        Ok(())
    }

    #[test]
    fn non_wav_bytes_are_refused_with_a_hint() {
        let err = decode(b"fLaC\x00\x00\x00\x22\x12\x00\x12\x00rest").expect_err("flac");
        assert_eq!(
            err.to_string(),
            "not a RIFF/WAVE file (starts with \"fLaC\\x00\\x00\\x00\\\"\\x12\\x00\\x12\\x00\"); \
             it looks like FLAC, export it as WAV"
        );
        assert!(decode(b"").expect_err("empty").to_string().contains("the input is empty"));
        assert!(matches!(decode(b"hello"), Err(WavError::NotWav { .. })));
        let avi = decode(b"RIFF\x04\x00\x00\x00AVI LIST").expect_err("avi");
        assert!(avi.to_string().contains("not of type WAVE"), "{avi}");
        assert!(matches!(decode(b"RIFX\x04\x00\x00\x00WAVE"), Err(WavError::BigEndian)));
    }

    #[test]
    fn unsupported_codecs_are_named() {
        let adpcm = riff(&[chunk(b"fmt ", &fmt_body(2, 1, 8_000, 256, 4)), chunk(b"data", &[])]);
        let err = decode(&adpcm).expect_err("adpcm");
        assert!(matches!(err, WavError::UnsupportedFormatTag { tag: 2, .. }));
        assert_eq!(err.to_string(), "unsupported format tag 0x0002 (ADPCM); use PCM or IEEE float");

        let mut ambisonic = [0u8; 16];
        ambisonic[0] = 1;
        ambisonic[2..].copy_from_slice(&AMBISONIC_TAIL);
        let err = decode(&riff(&[
            chunk(b"fmt ", &fmt_ext_body(4, 16, 16, ambisonic)),
            chunk(b"data", &[]),
        ]))
        .expect_err("ambisonic");
        assert_eq!(
            err.to_string(),
            "unsupported WAVE_FORMAT_EXTENSIBLE sub-format {00000001-0721-11D3-8644-C8C1CA000000} \
             (ambisonic B-format); use PCM or IEEE float"
        );
        let err = decode(&riff(&[
            chunk(b"fmt ", &fmt_ext_body(1, 8, 8, subtype_guid(7))),
            chunk(b"data", &[]),
        ]))
        .expect_err("µ-law");
        assert!(err.to_string().contains("{00000007-0000-0010-8000-00AA00389B71} (µ-law)"));
    }

    #[test]
    fn absurd_sizes_are_errors_not_allocations() {
        let mut file = riff(&[chunk(b"fmt ", &fmt_body(1, 1, 8_000, 2, 16))]);
        file.extend_from_slice(b"data\xF0\xFF\xFF\xFF");
        file.extend_from_slice(&[0; 56]);
        let err = decode(&file).expect_err("4 GB in 100 bytes");
        assert!(matches!(err, WavError::Truncated { declared: 0xFFFF_FFF0, present: 56 }));
        assert!(err.to_string().contains("4 294 967 280 bytes"), "{err}");

        let mut list = riff(&[chunk(b"fmt ", &fmt_body(1, 1, 8_000, 2, 16))]);
        list.extend_from_slice(b"LIST\x00\x00\x00\x80");
        let err = decode(&list).expect_err("huge LIST");
        assert!(matches!(err, WavError::ChunkTruncated { declared: 0x8000_0000, present: 0, .. }));

        let mut many = riff(&[chunk(b"fmt ", &fmt_body(1, 1, 8_000, 2, 16))]);
        many.extend(std::iter::repeat_n(chunk(b"JUNK", &[]), MAX_CHUNKS + 1).flatten());
        assert!(matches!(decode(&many), Err(WavError::TooManyChunks { .. })));
    }

    #[test]
    fn streaming_placeholders_mean_to_the_end_of_the_stream() -> TestResult {
        let samples = pcm16_mono(&[5, 6, 7]);
        let fmt = chunk(b"fmt ", &fmt_body(1, 1, 8_000, 2, 16));
        for (riff_size, data_size) in [(u32::MAX, u32::MAX), (0, 0), (36, 0), (1000, u32::MAX)] {
            let mut file = b"RIFF".to_vec();
            file.extend_from_slice(&riff_size.to_le_bytes());
            file.extend_from_slice(b"WAVE");
            file.extend_from_slice(&fmt);
            file.extend_from_slice(b"data");
            file.extend_from_slice(&data_size.to_le_bytes());
            file.extend_from_slice(&samples);
            file.push(0x55); // a trailing partial frame
            let wav = decode(&file)?;
            assert_eq!(wav.info.frames, 3, "riff {riff_size:#x} data {data_size:#x}");
            assert_eq!(wav.info.data_bytes, 6);
            assert_eq!(wav.channels, vec![vec![5.0 / 32_768.0, 6.0 / 32_768.0, 7.0 / 32_768.0]]);
        }
        // A genuinely empty data chunk followed by metadata covered by the RIFF size.
        let empty = riff(&[fmt, chunk(b"data", &[]), chunk(b"LIST", b"INFO")]);
        assert_eq!(decode(&empty)?.info.frames, 0);
        Ok(())
    }

    fn rf64(form: &[u8; 4], chunks: &[Vec<u8>]) -> Vec<u8> {
        let mut out = form.to_vec();
        out.extend_from_slice(&u32::MAX.to_le_bytes());
        out.extend_from_slice(b"WAVE");
        out.extend_from_slice(&chunks.concat());
        out
    }

    fn ds64(data_bytes: u64) -> Vec<u8> {
        let body: Vec<u8> =
            [&0u64.to_le_bytes()[..], &data_bytes.to_le_bytes(), &0u64.to_le_bytes(), &[0; 4]]
                .concat();
        chunk(b"ds64", &body)
    }

    #[test]
    fn rf64_takes_the_data_size_from_ds64() -> TestResult {
        let mut data = b"data\xFF\xFF\xFF\xFF".to_vec();
        data.extend_from_slice(&pcm16_mono(&[1, -2, 3]));
        data.extend_from_slice(&chunk(b"LIST", b"INFO")); // after the data: not samples
        for form in [b"RF64", b"BW64"] {
            let file =
                rf64(form, &[ds64(6), chunk(b"fmt ", &fmt_body(1, 1, 8_000, 2, 16)), data.clone()]);
            let wav = decode(&file)?;
            assert_eq!((wav.info.frames, wav.info.data_offset), (3, 12 + 36 + 24 + 8));
            assert_eq!(wav.channels, vec![vec![1.0 / 32_768.0, -2.0 / 32_768.0, 3.0 / 32_768.0]]);
        }
        let fmt = chunk(b"fmt ", &fmt_body(1, 1, 8_000, 2, 16));
        let err = decode(&rf64(b"RF64", &[fmt.clone(), data.clone()])).expect_err("no ds64");
        assert!(matches!(err, WavError::MissingDs64));
        let err = decode(&rf64(b"RF64", &[ds64(1 << 40), fmt.clone(), data])).expect_err("big");
        assert!(matches!(err, WavError::Truncated { declared: 1_099_511_627_776, present: 18 }));
        let mut short_ds64 = chunk(b"ds64", &[0; 20]);
        short_ds64.extend_from_slice(&fmt);
        let err = decode(&rf64(b"RF64", &[short_ds64])).expect_err("short ds64");
        assert!(matches!(err, WavError::Ds64TooShort { bytes: 20 }));
        Ok(())
    }

    #[test]
    fn read_decodes_in_blocks_from_the_current_position() -> TestResult {
        let input = vec![noise(8, 30_000), noise(9, 30_000), noise(10, 30_000)];
        let bytes = encode(&input, 96_000, SampleFormat::I24, true)?;
        let mut stream = b"prefix".to_vec();
        stream.extend_from_slice(&bytes);
        let mut cursor = Cursor::new(&stream);
        cursor.set_position(6);
        let wav = read(&mut cursor)?;
        assert_eq!(wav.info.data_offset, 6 + 68);
        assert_eq!(wav.channels, decode(&bytes)?.channels);
        assert_eq!(wav.channels[2].len(), 30_000);
        assert!((wav.info.duration_s() - 0.3125).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn encode_refuses_what_a_wav_file_cannot_hold() {
        let err = encode(&[vec![0.0; 3], vec![0.0; 2]], 8_000, SampleFormat::I16, false)
            .expect_err("lengths");
        assert_eq!(err.to_string(), "channel 1 has 2 samples but channel 0 has 3");
        assert!(matches!(
            encode(&[], 8_000, SampleFormat::I16, false),
            Err(WavError::ZeroChannels)
        ));
        assert!(matches!(
            encode(&[vec![0.0]], 0, SampleFormat::I16, false),
            Err(WavError::ZeroSampleRate)
        ));
        let err =
            encode(&[vec![0.0], vec![f64::NAN]], 8_000, SampleFormat::F32, false).expect_err("NaN");
        assert!(matches!(err, WavError::NonFinite { channel: 1, frame: 0, .. }), "{err}");
        let err = encode(&vec![Vec::new(); 8_192], 8_000, SampleFormat::F64, false)
            .expect_err("65 536-byte frames");
        assert!(matches!(err, WavError::TooManyChannels { channels: 8_192, .. }));
        assert!(matches!(
            encode(&vec![Vec::new(); 70_000], 8_000, SampleFormat::U8, false),
            Err(WavError::TooManyChannels { .. })
        ));
        assert!(matches!(
            encode(&[vec![0.0]], u32::MAX, SampleFormat::I16, false),
            Err(WavError::ByteRateOverflow { .. })
        ));
    }

    #[test]
    fn extensible_recommendation_follows_microsofts_rule() {
        assert!(!extensible_recommended(1, SampleFormat::I16));
        assert!(!extensible_recommended(2, SampleFormat::F32));
        assert!(extensible_recommended(2, SampleFormat::I24));
        assert!(extensible_recommended(3, SampleFormat::U8));
    }

    #[test]
    fn digits_are_grouped_in_threes() {
        let grouped: Vec<String> = [0, 999, 1_000, 1_200_000].iter().map(group_digits).collect();
        assert_eq!(grouped, ["0", "999", "1 000", "1 200 000"]);
    }
}
