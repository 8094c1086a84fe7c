//! What each fuzz target checks, shared by the cargo-fuzz targets (`fuzz_targets/`) and by the
//! regression test that replays every saved input (`tests/api/fuzz_regressions.rs`). Every
//! function must return for every input: a panic is the failure.

use std::path::PathBuf;
use std::sync::OnceLock;

use avrecon::config::Limits;
use avrecon::core::formats::{image_header, sniff_media_type, wav};
use avrecon::core::sonar::aris::ArisRecording;
use avrecon::jobs::Registry;
use avrecon::jobs::intake::accept;
use avrecon::jobs::pipeline::UploadedPart;

/// The WAV reader: the header reader and the full decoder answer every input with a value or an
/// error, never a panic, a hang or an allocation the data cannot back; when both succeed they
/// agree.
pub fn wav(data: &[u8]) {
    let info = wav::read_info(&mut std::io::Cursor::new(data));
    if let Ok(decoded) = wav::decode(data) {
        let info = info.expect("decode succeeded, so the header reads");
        assert_eq!(usize::from(info.channels), decoded.channels.len());
        assert_eq!(info, decoded.info);
    }
}

/// The ARIS reader: parsing, every frame's header and geometry, and its image.
pub fn aris(data: &[u8]) {
    let Ok(recording) = ArisRecording::parse(data) else { return };
    // The frames counted from the file size fit in the file.
    assert!(recording.frame_count() * recording.frame_bytes() <= data.len());
    for index in 0..recording.frame_count().min(4) {
        if let Ok(header) = recording.frame_header(index) {
            let _ = header.geometry();
        }
        let _ = recording.frame(index);
    }
    assert!(recording.frame_header(recording.frame_count()).is_err());
}

/// Small, so the fuzzer spends its time in headers rather than in big decodes.
const MAX_PIXELS: u64 = 1 << 16;

/// Image sniffing, header reading and limited decoding: a header that declares more pixels than
/// the limit is refused before any decoder allocates for it.
pub fn image_header(data: &[u8]) {
    let _ = sniff_media_type(&data[..data.len().min(64)]);
    if let Ok(header) = image_header::read_header(std::io::Cursor::new(data), MAX_PIXELS) {
        assert!(u64::from(header.width) * u64::from(header.height) <= MAX_PIXELS);
    }
    if let Ok(image) = image_header::decode_luma16(data, MAX_PIXELS) {
        assert!(u64::from(image.width()) * u64::from(image.height()) <= MAX_PIXELS);
    }
}

struct Fixture {
    _dir: tempfile::TempDir,
    parts: Vec<UploadedPart>,
    registry: Registry,
}

/// Real file parts for the manifest target: two small grey PNG frames, an RGB pair, a 2-channel
/// WAV, so the fuzzer reaches past "missing part" into the checks of poses, arrays and sensors.
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut parts = Vec::new();
        let mut add = |name: &str, index: u32, bytes: Vec<u8>| {
            let path: PathBuf = dir.path().join(format!("{name}-{index}"));
            std::fs::write(&path, &bytes).expect("write part");
            parts.push(UploadedPart {
                part: name.to_owned(),
                index,
                path,
                bytes: bytes.len() as u64,
                media_type: sniff_media_type(&bytes).to_owned(),
            });
        };
        let png = |image: image::DynamicImage| {
            let mut out = std::io::Cursor::new(Vec::new());
            image.write_to(&mut out, image::ImageFormat::Png).expect("png");
            out.into_inner()
        };
        let grey = image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(16, 32, |x, y| {
            image::Luma([(x * 7 + y * 3) as u8])
        }));
        add("frame", 0, png(grey.clone()));
        add("frame", 1, png(grey));
        let rgb = image::DynamicImage::ImageRgb8(image::RgbImage::new(64, 32));
        add("top", 0, png(rgb.clone()));
        add("bottom", 0, png(rgb));
        let samples = vec![vec![0.0f64; 4800], vec![0.5f64; 4800]];
        add("rir", 0, wav::encode(&samples, 48_000, wav::SampleFormat::I16, false).expect("wav"));
        Fixture { _dir: dir, parts, registry: avrecon::kinds::shipped() }
    })
}

/// The manifest parser and every kind's validation: every input ends in `Ok` or a problem with
/// a 4xx status.
pub fn manifest(data: &[u8]) {
    let f = fixture();
    let limits = Limits::default();
    for parts in [&f.parts[..], &f.parts[..2], &[][..]] {
        if let Err(problem) = accept(&f.registry, data, parts, &limits) {
            assert!((400..500).contains(&problem.status), "{problem:?}");
        }
    }
}
