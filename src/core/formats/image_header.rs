//! Image file type and dimensions read from the header alone, so the pixel limit is enforced
//! before any pixel is decoded. Decoding itself (with the same limits) is [`decode_rgb8`] and
//! [`decode_luma16`].

use std::io::{BufRead, Cursor, Seek};

use image::{ImageDecoder, ImageFormat, ImageReader, Limits};

/// The image formats the service accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    Png,
    Jpeg,
    Tiff,
}

impl ImageKind {
    pub fn media_type(self) -> &'static str {
        match self {
            ImageKind::Png => "image/png",
            ImageKind::Jpeg => "image/jpeg",
            ImageKind::Tiff => "image/tiff",
        }
    }

    fn format(self) -> ImageFormat {
        match self {
            ImageKind::Png => ImageFormat::Png,
            ImageKind::Jpeg => ImageFormat::Jpeg,
            ImageKind::Tiff => ImageFormat::Tiff,
        }
    }
}

/// What an image header says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageHeader {
    pub kind: ImageKind,
    pub width: u32,
    pub height: u32,
    /// Colour channels (1 grey, 2 grey + alpha, 3 RGB, 4 RGBA).
    pub channels: u8,
    /// Bits per channel (8 or 16; 32 for float TIFF).
    pub bits_per_channel: u8,
}

impl ImageHeader {
    pub fn pixels(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ImageHeaderError {
    #[error("not a PNG, JPEG or TIFF image")]
    NotAnImage,
    #[error("{0} images are not accepted; use PNG, JPEG or TIFF")]
    UnsupportedFormat(&'static str),
    #[error("unreadable {kind:?} header: {message}")]
    BadHeader { kind: ImageKind, message: String },
    #[error("image is {width}×{height} = {pixels} pixels, over the limit of {limit}")]
    TooLarge { width: u32, height: u32, pixels: u64, limit: u64 },
    #[error("cannot decode image: {0}")]
    Decode(String),
}

/// Recognise an image from its first bytes. `Ok(None)` means "not an image at all".
///
/// # Errors
/// [`ImageHeaderError::UnsupportedFormat`] for image formats we recognise but do not accept.
pub fn sniff(prefix: &[u8]) -> Result<Option<ImageKind>, ImageHeaderError> {
    if prefix.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Ok(Some(ImageKind::Png));
    }
    if prefix.starts_with(&[0xFF, 0xD8, 0xFF]) {
        return Ok(Some(ImageKind::Jpeg));
    }
    if prefix.starts_with(b"II*\0") || prefix.starts_with(b"MM\0*") {
        return Ok(Some(ImageKind::Tiff));
    }
    let other = if prefix.starts_with(b"GIF8") {
        Some("GIF")
    } else if prefix.starts_with(b"BM") && prefix.len() >= 14 {
        Some("BMP")
    } else if prefix.len() >= 12 && &prefix[0..4] == b"RIFF" && &prefix[8..12] == b"WEBP" {
        Some("WebP")
    } else if prefix.len() >= 12 && &prefix[4..8] == b"ftyp" {
        Some("HEIF/AVIF")
    } else if prefix.starts_with(&[0x76, 0x2F, 0x31, 0x01]) {
        Some("OpenEXR")
    } else if prefix.starts_with(b"II+\0") || prefix.starts_with(b"MM\0+") {
        Some("BigTIFF")
    } else {
        None
    };
    match other {
        Some(name) => Err(ImageHeaderError::UnsupportedFormat(name)),
        None => Ok(None),
    }
}

/// Read type, size and pixel format from the header, without decoding pixels.
///
/// # Errors
/// [`ImageHeaderError::NotAnImage`] / [`ImageHeaderError::UnsupportedFormat`] for other files,
/// [`ImageHeaderError::BadHeader`] when the header cannot be parsed,
/// [`ImageHeaderError::TooLarge`] when `width × height > max_pixels`.
pub fn read_header<R: BufRead + Seek>(
    mut reader: R,
    max_pixels: u64,
) -> Result<ImageHeader, ImageHeaderError> {
    let mut prefix = [0u8; 32];
    let n = read_prefix(&mut reader, &mut prefix)
        .map_err(|e| ImageHeaderError::Decode(e.to_string()))?;
    let kind = sniff(&prefix[..n])?.ok_or(ImageHeaderError::NotAnImage)?;
    // A PNG's size is in its first chunk (IHDR): check it before any decoder sees the file.
    if kind == ImageKind::Png && n >= 24 && &prefix[12..16] == b"IHDR" {
        let width = u32::from_be_bytes([prefix[16], prefix[17], prefix[18], prefix[19]]);
        let height = u32::from_be_bytes([prefix[20], prefix[21], prefix[22], prefix[23]]);
        let pixels = u64::from(width) * u64::from(height);
        if pixels > max_pixels {
            return Err(ImageHeaderError::TooLarge { width, height, pixels, limit: max_pixels });
        }
    }
    let bad = |e: image::ImageError| ImageHeaderError::BadHeader { kind, message: e.to_string() };
    let decoder = ImageReader::with_format(reader, kind.format()).into_decoder().map_err(bad)?;
    let (width, height) = decoder.dimensions();
    let colour = decoder.color_type();
    let header = ImageHeader {
        kind,
        width,
        height,
        channels: colour.channel_count(),
        bits_per_channel: (colour.bits_per_pixel() / u16::from(colour.channel_count().max(1)))
            as u8,
    };
    if header.pixels() > max_pixels {
        return Err(ImageHeaderError::TooLarge {
            width,
            height,
            pixels: header.pixels(),
            limit: max_pixels,
        });
    }
    Ok(header)
}

fn read_prefix<R: BufRead + Seek>(reader: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let start = reader.stream_position()?;
    let mut filled = 0;
    while filled < buf.len() {
        let n = reader.read(&mut buf[filled..])?;
        if n == 0 {
            break;
        }
        filled += n;
    }
    reader.seek(std::io::SeekFrom::Start(start))?;
    Ok(filled)
}

fn limited_reader(
    bytes: &[u8],
    max_pixels: u64,
) -> Result<ImageReader<Cursor<&[u8]>>, ImageHeaderError> {
    let header = read_header(Cursor::new(bytes), max_pixels)?;
    let mut reader = ImageReader::with_format(Cursor::new(bytes), header.kind.format());
    let mut limits = Limits::default();
    limits.max_image_width = Some(header.width);
    limits.max_image_height = Some(header.height);
    // Room for the decoded image at 16 bit × 4 channels, plus the decoder's working memory.
    limits.max_alloc = Some(header.pixels().saturating_mul(8).saturating_add(64 << 20));
    reader.limits(limits);
    Ok(reader)
}

/// Decode an image to 8-bit RGB, refusing it before decoding when it exceeds `max_pixels`.
///
/// # Errors
/// Any [`ImageHeaderError`] from [`read_header`], or [`ImageHeaderError::Decode`] for corrupt data.
pub fn decode_rgb8(bytes: &[u8], max_pixels: u64) -> Result<image::RgbImage, ImageHeaderError> {
    let image = limited_reader(bytes, max_pixels)?
        .decode()
        .map_err(|e| ImageHeaderError::Decode(e.to_string()))?;
    Ok(image.into_rgb8())
}

/// Decode an image to 16-bit grey (8-bit input is scaled to the full 16-bit range).
///
/// # Errors
/// As [`decode_rgb8`].
pub fn decode_luma16(
    bytes: &[u8],
    max_pixels: u64,
) -> Result<image::ImageBuffer<image::Luma<u16>, Vec<u16>>, ImageHeaderError> {
    let image = limited_reader(bytes, max_pixels)?
        .decode()
        .map_err(|e| ImageHeaderError::Decode(e.to_string()))?;
    Ok(image.into_luma16())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(width: u32, height: u32) -> Vec<u8> {
        let img = image::RgbImage::from_pixel(width, height, image::Rgb([10, 20, 30]));
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Png).expect("encode");
        out.into_inner()
    }

    /// A PNG whose IHDR declares `width × height` but which carries no pixel data at all.
    fn png_header_only(width: u32, height: u32) -> Vec<u8> {
        let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = b"IHDR".to_vec();
        ihdr.extend(width.to_be_bytes());
        ihdr.extend(height.to_be_bytes());
        ihdr.extend([8, 2, 0, 0, 0]);
        bytes.extend(13u32.to_be_bytes());
        bytes.extend(&ihdr);
        bytes.extend(crc32(&ihdr).to_be_bytes());
        bytes
    }

    fn crc32(data: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
            }
        }
        !crc
    }

    #[test]
    fn reads_png_dimensions() {
        let h = read_header(Cursor::new(png(64, 32)), 1 << 20).expect("header");
        assert_eq!(
            (h.kind, h.width, h.height, h.channels, h.bits_per_channel),
            (ImageKind::Png, 64, 32, 3, 8)
        );
    }

    #[test]
    fn huge_declared_size_is_refused_from_the_header() {
        let bytes = png_header_only(100_000, 50_000);
        match read_header(Cursor::new(&bytes), 20_000_000) {
            Err(ImageHeaderError::TooLarge { width: 100_000, height: 50_000, .. }) => {}
            other => panic!("expected TooLarge, got {other:?}"),
        }
        assert!(matches!(decode_rgb8(&bytes, 20_000_000), Err(ImageHeaderError::TooLarge { .. })));
    }

    #[test]
    fn other_formats_are_named() {
        assert!(matches!(sniff(b"GIF89a......"), Err(ImageHeaderError::UnsupportedFormat("GIF"))));
        assert!(matches!(
            sniff(b"RIFF\0\0\0\0WEBPVP8 "),
            Err(ImageHeaderError::UnsupportedFormat("WebP"))
        ));
        assert!(matches!(sniff(b"{\"kind\": 1}"), Ok(None)));
    }

    #[test]
    fn truncated_png_fails_to_decode_without_panicking() {
        let bytes = png(64, 32);
        let cut = &bytes[..bytes.len() / 2];
        assert!(decode_rgb8(cut, 1 << 20).is_err());
        let img = decode_rgb8(&bytes, 1 << 20).expect("decode");
        assert_eq!(img.get_pixel(3, 3).0, [10, 20, 30]);
    }
}
