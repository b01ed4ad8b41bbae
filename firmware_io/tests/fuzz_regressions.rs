//! Inputs the fuzz targets (fuzz/, see docs/fuzzing.md) once crashed on, kept as regression
//! tests: each must now be handled without a panic, with the stated result.

use firmware_io::codec::{check_frame, BadFrame, FrameCheck, FrameParser, Parsed};

/// mavlink_ingest, crash-5d2041c2: `check_frame` on 8 bytes whose MAVLink 2 header announces a
/// 46-byte payload read past the end of the slice ("index out of bounds: the len is 8").
#[test]
fn check_frame_on_a_slice_shorter_than_its_header_says() {
    let input = [0x40u8, 0xfd, 0x2e, 0x00, 0x00, 0x10, 0xff, 0xcb, 0xcd];
    let stream = &input[1..];
    assert_eq!(check_frame(stream), FrameCheck::Bad(BadFrame::Length));
    assert_eq!(check_frame(&[]), FrameCheck::Bad(BadFrame::Length));
    assert_eq!(
        check_frame(&[0x00, 0x01]),
        FrameCheck::Bad(BadFrame::Length)
    );
    // One byte too many is not a frame either.
    let mut long = vec![0xfdu8, 0x00, 0x00, 0, 0, 1, 1, 0, 0, 0, 0, 0];
    long.push(0);
    assert_eq!(check_frame(&long), FrameCheck::Bad(BadFrame::Length));

    // The streaming parser on the same bytes waits for the rest of the frame.
    let mut p = FrameParser::new();
    assert_eq!(p.push(stream), stream.len());
    assert!(
        p.next_frame().is_none(),
        "an incomplete frame is not emitted"
    );
    assert_eq!(p.buffered(), stream.len());
    // Followed by garbage long enough to complete the announced length, it is skipped.
    p.push(&[0u8; 64]);
    let mut skipped = 0;
    while let Some(x) = p.next_frame() {
        match x {
            Parsed::Skipped { len, .. } => skipped += len,
            Parsed::Frame(_) => panic!("garbage accepted as a frame"),
        }
    }
    assert_eq!(skipped, stream.len() + 64);
}
