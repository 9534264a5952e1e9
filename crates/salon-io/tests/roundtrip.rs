//! What we write reads back, in every compression, with and without a summary; the
//! summary points where it says; message conversions keep their values.

use salon_core::image::RgbImage;
use salon_io::mcap::{McapWriter, WriteOptions};
use salon_io::messages::*;
use salon_io::schemas::MessageType;
use salon_io::{Compression, Recording, Value};

/// Every message, read as a stream (linearly, in file order) and as a file in memory (by the
/// summary, in log-time order): the same messages either way, as the file's are in order.
fn read(bytes: Vec<u8>) -> Vec<salon_io::RawMessage> {
    let stream: Vec<_> = Recording::from_reader(Box::new(std::io::Cursor::new(bytes.clone())), "test")
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    let indexed: Vec<_> = Recording::from_bytes(bytes, "test").unwrap().map(|m| m.unwrap()).collect();
    let key = |m: &salon_io::RawMessage| (m.channel.topic.clone(), m.log_time_ns, m.data.clone());
    assert_eq!(stream.iter().map(key).collect::<Vec<_>>(), indexed.iter().map(key).collect::<Vec<_>>());
    stream
}

fn sample_file(options: WriteOptions) -> (Vec<u8>, Vec<ImuSampleRow>) {
    let imu_type = MessageType::new("sensor_msgs/Imu").unwrap();
    let float_type = MessageType::new("std_msgs/Float32").unwrap();
    let mut w = McapWriter::new(vec![], options).unwrap();
    let imu_ch = w.add_channel("/imu", &imu_type.name, &imu_type.schema).unwrap();
    let f_ch = w.add_channel("/f", &float_type.name, &float_type.schema).unwrap();
    let mut rows = vec![];
    for i in 0..500i64 {
        let s = salon_core::ImuSample {
            stamp_ns: 1_000_000_000 + i * 10_000_000,
            accel_mps2: [0.01 * i as f64, -1.5, 9.81],
            gyro_rps: [0.0, 0.5, -(i as f64)],
        };
        w.write(imu_ch, s.stamp_ns as u64, &imu_type.encode(&imu_value(&s, "imu")).unwrap()).unwrap();
        if i % 5 == 0 {
            let v = Value::record([("data", Value::Float(i as f64 * 0.25))]);
            w.write(f_ch, s.stamp_ns as u64, &float_type.encode(&v).unwrap()).unwrap();
        }
        rows.push(ImuSampleRow(s));
    }
    (w.finish().unwrap(), rows)
}

#[derive(Debug, PartialEq)]
struct ImuSampleRow(salon_core::ImuSample);

#[test]
fn every_compression_with_and_without_summary_reads_back() {
    for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
        for summary in [true, false] {
            let (bytes, rows) = sample_file(WriteOptions { compression, chunk_bytes: 4096, summary });
            let messages = read(bytes);
            let imus: Vec<_> = messages
                .iter()
                .filter(|m| m.channel.topic == "/imu")
                .map(|m| ImuSampleRow(imu(&m.channel.decode(&m.data).unwrap()).unwrap()))
                .collect();
            assert_eq!(imus, rows, "{compression:?} summary {summary}");
            let floats: Vec<f64> = messages
                .iter()
                .filter(|m| m.channel.topic == "/f")
                .map(|m| float_data(&m.channel.decode(&m.data).unwrap()).unwrap())
                .collect();
            assert_eq!(floats.len(), 100);
            assert_eq!(floats[7], 35.0 * 0.25);
        }
    }
}

/// Every message (log time, payload) of a damaged file read from memory, and the errors, which
/// must all come after the last message.
fn read_damaged(bytes: Vec<u8>) -> (Vec<(i64, Vec<u8>)>, Vec<String>) {
    let (mut got, mut errors) = (vec![], vec![]);
    for m in Recording::from_bytes(bytes, "damaged").unwrap() {
        match m {
            Ok(m) => {
                assert!(errors.is_empty(), "a message after the error");
                got.push((m.log_time_ns, m.data));
            }
            Err(e) => errors.push(e.to_string()),
        }
    }
    (got, errors)
}

/// A chunk whose compressed data is destroyed gives nothing back: every message of the other chunks
/// comes back, in order, then one error that names the damage.
#[test]
fn a_damaged_chunk_is_left_out_and_the_rest_read() {
    let float_type = MessageType::new("std_msgs/Float32").unwrap();
    let mut w =
        McapWriter::new(vec![], WriteOptions { compression: Compression::Zstd, chunk_bytes: 1000, summary: true })
            .unwrap();
    let channel = w.add_channel("/f", &float_type.name, &float_type.schema).unwrap();
    for i in 0..300u64 {
        let v = Value::record([("data", Value::Float(i as f64))]);
        w.write(channel, 1_000 + i * 1_000, &float_type.encode(&v).unwrap()).unwrap();
    }
    let mut bytes = w.finish().unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(summary.chunk_indexes.len() > 5, "{} chunks", summary.chunk_indexes.len());
    let damaged = &summary.chunk_indexes[3];
    let start = damaged.compressed_data_offset().unwrap() as usize;
    bytes[start..start + damaged.compressed_size as usize].fill(0xFF);
    // The messages the damaged chunk held, by its time range (one message per microsecond).
    let lost = |t: i64| (damaged.message_start_time as i64..=damaged.message_end_time as i64).contains(&t);
    let expected: Vec<i64> = (0..300).map(|i| 1_000 + i * 1_000).filter(|&t| !lost(t)).collect();
    assert!(expected.len() < 300);
    let (got, errors) = read_damaged(bytes);
    assert_eq!(got.iter().map(|m| m.0).collect::<Vec<_>>(), expected);
    assert_eq!(errors.len(), 1, "{errors:?}");
    // Its compressed data is all 0xFF: the streaming decoder gets nothing back from it either.
    assert!(errors[0].contains("1 damaged chunk(s): 0 of their messages recovered"), "{}", errors[0]);
}

/// A chunk the indexed reader refuses (one of its records claims more than the chunk holds) is
/// read on by the streaming decoder as far as it gets: the messages before the broken record come
/// back, in their place in log-time order, then one error that counts them.
#[test]
fn a_damaged_chunk_gives_back_its_messages_before_the_damage() {
    let float_type = MessageType::new("std_msgs/Float32").unwrap();
    let options = WriteOptions { compression: Compression::None, chunk_bytes: 1000, summary: true };
    let mut w = McapWriter::new(vec![], options).unwrap();
    let channel = w.add_channel("/f", &float_type.name, &float_type.schema).unwrap();
    let payload = |i: u64| float_type.encode(&Value::record([("data", Value::Float(i as f64))])).unwrap();
    for i in 0..300u64 {
        w.write(channel, 1_000 + i * 1_000, &payload(i)).unwrap();
    }
    let mut bytes = w.finish().unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let damaged = &summary.chunk_indexes[3];
    // Walk the chunk's records (opcode, u64 length, body) to its fifth message; break its length.
    let mut at = damaged.compressed_data_offset().unwrap() as usize;
    let mut messages_before = 0;
    loop {
        let (opcode, length) = (bytes[at], u64_at(&bytes, at + 1) as usize);
        if opcode == 0x05 {
            if messages_before == 4 {
                break;
            }
            messages_before += 1;
        }
        at += 9 + length;
    }
    bytes[at + 1..at + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let first_lost = damaged.message_start_time as i64 + 4 * 1_000;
    let lost = |t: i64| (first_lost..=damaged.message_end_time as i64).contains(&t);
    let expected: Vec<(i64, Vec<u8>)> =
        (0..300u64).map(|i| ((1_000 + i * 1_000) as i64, payload(i))).filter(|(t, _)| !lost(*t)).collect();
    let (got, errors) = read_damaged(bytes);
    assert_eq!(got, expected);
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].contains("1 damaged chunk(s): 4 of their messages recovered"), "{}", errors[0]);
}

/// A record that claims more than the file could ever expand to is refused at once, in a file
/// read linearly (no summary): the crate's reader would otherwise zero-fill a buffer of the
/// claimed size before finding the file too short, so one flipped length byte cost gigabytes.
#[test]
fn a_record_claiming_gigabytes_is_refused_not_allocated() {
    let (mut bytes, _) =
        sample_file(WriteOptions { compression: Compression::None, chunk_bytes: 4096, summary: false });
    // The magic (8 bytes), the header record (opcode, u64 length, body), then the first record.
    let first = 8 + 9 + u64_at(&bytes, 9) as usize;
    bytes[first + 1..first + 9].copy_from_slice(&(3u64 << 30).to_le_bytes());
    // In memory and as a file: both know the file's size, which bounds a record (256 times it).
    let file = std::env::temp_dir().join(format!("salon-claims-3gib-{}.mcap", std::process::id()));
    std::fs::write(&file, &bytes).unwrap();
    for read in [Recording::from_bytes(bytes, "in memory"), Recording::open(&file)] {
        let errors: Vec<String> = read.unwrap().filter_map(|m| m.err()).map(|e| e.to_string()).collect();
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert!(errors[0].contains("length exceeds limit"), "{}", errors[0]);
    }
    std::fs::remove_file(&file).unwrap();
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

#[test]
fn the_summary_indexes_the_chunks_and_counts_the_messages() {
    let (bytes, _) = sample_file(WriteOptions { compression: Compression::Zstd, chunk_bytes: 4096, summary: true });
    let n = bytes.len();
    assert_eq!(&bytes[n - 8..], b"\x89MCAP0\r\n");
    let footer = n - 8 - 29;
    assert_eq!(bytes[footer], 0x02);
    let summary_start = u64_at(&bytes, footer + 9) as usize;
    let offsets_start = u64_at(&bytes, footer + 17) as usize;
    let crc = u32::from_le_bytes(bytes[footer + 25..footer + 29].try_into().unwrap());
    assert_eq!(crc, crc32fast::hash(&bytes[summary_start..footer + 25]), "summary CRC per the spec");
    let (mut chunk_indexes, mut message_count) = (0, 0);
    let mut at = summary_start;
    while at < offsets_start {
        let (op, len) = (bytes[at], u64_at(&bytes, at + 1) as usize);
        let body = &bytes[at + 9..at + 9 + len];
        match op {
            0x08 => {
                // Each chunk index points at a chunk record of its stated length.
                let (start, length) = (u64_at(body, 16) as usize, u64_at(body, 24) as usize);
                assert_eq!(bytes[start], 0x06);
                assert_eq!(u64_at(&bytes, start + 1) as usize + 9, length);
                chunk_indexes += 1;
            }
            0x0B => message_count = u64_at(body, 0),
            _ => {}
        }
        at += 9 + len;
    }
    assert_eq!(message_count, 600);
    assert!(chunk_indexes > 5, "{chunk_indexes}");
}

#[test]
fn writing_is_deterministic() {
    let opts = WriteOptions::default();
    assert_eq!(sample_file(opts).0, sample_file(opts).0);
}

/// A minimal ROS 1 bag writer for the test: one chunk, compressed as asked.
fn ros1_bag(compression: &str, messages: &[(u32, u32, Vec<u8>)], definition: &str) -> Vec<u8> {
    fn field(name: &str, value: &[u8]) -> Vec<u8> {
        let mut f = ((name.len() + 1 + value.len()) as u32).to_le_bytes().to_vec();
        f.extend_from_slice(name.as_bytes());
        f.push(b'=');
        f.extend_from_slice(value);
        f
    }
    fn record(header: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
        let h: Vec<u8> = header.concat();
        [&(h.len() as u32).to_le_bytes()[..], &h, &(data.len() as u32).to_le_bytes(), data].concat()
    }
    let conn_header = [
        field("topic", b"/data"),
        field("type", b"std_msgs/Float32"),
        field("md5sum", b"73fcbf46b49191e672908e50842a83d4"),
        field("message_definition", definition.as_bytes()),
    ]
    .concat();
    let mut inner =
        record(&[field("op", &[0x07]), field("conn", &0u32.to_le_bytes()), field("topic", b"/data")], &conn_header);
    for (sec, nsec, data) in messages {
        let time = [sec.to_le_bytes(), nsec.to_le_bytes()].concat();
        inner.extend(record(&[field("op", &[0x02]), field("conn", &0u32.to_le_bytes()), field("time", &time)], data));
    }
    let compressed = match compression {
        "lz4" => {
            use std::io::Write;
            let mut e = lz4_flex::frame::FrameEncoder::new(vec![]);
            e.write_all(&inner).unwrap();
            e.finish().unwrap()
        }
        _ => inner.clone(),
    };
    let mut bag = b"#ROSBAG V2.0\n".to_vec();
    bag.extend(record(&[field("op", &[0x03]), field("index_pos", &0u64.to_le_bytes())], &[b' '; 64]));
    bag.extend(record(
        &[
            field("op", &[0x05]),
            field("compression", compression.as_bytes()),
            field("size", &(inner.len() as u32).to_le_bytes()),
        ],
        &compressed,
    ));
    bag
}

#[test]
fn lz4_and_uncompressed_ros1_chunks_read() {
    let messages: Vec<(u32, u32, Vec<u8>)> =
        (0..50).map(|i| (100 + i, 5 * i, (i as f32 * 1.5).to_le_bytes().to_vec())).collect();
    for compression in ["lz4", "none"] {
        let bag = ros1_bag(compression, &messages, "float32 data\n");
        let read = read(bag);
        assert_eq!(read.len(), 50, "{compression}");
        for (i, m) in read.iter().enumerate() {
            assert_eq!(m.log_time_ns, (100 + i as i64) * 1_000_000_000 + 5 * i as i64);
            assert_eq!(float_data(&m.channel.decode(&m.data).unwrap()).unwrap(), i as f64 * 1.5);
        }
    }
}

fn image_message(
    encoding: &str,
    channels: usize,
    width: usize,
    height: usize,
    step: usize,
    fill: impl Fn(usize, usize, usize) -> u8,
) -> Value {
    let mut data = vec![0u8; step * height];
    for y in 0..height {
        for x in 0..width {
            for c in 0..channels {
                data[y * step + x * channels + c] = fill(x, y, c);
            }
        }
    }
    Value::record([
        ("header", header(0, "cam")),
        ("height", Value::UInt(height as u64)),
        ("width", Value::UInt(width as u64)),
        ("encoding", Value::Str(encoding.into())),
        ("is_bigendian", Value::UInt(0)),
        ("step", Value::UInt(step as u64)),
        ("data", Value::Bytes(data)),
    ])
}

#[test]
fn raw_images_of_every_encoding_become_rgb() {
    let (w, h) = (5, 3);
    let rgb_of = |x: usize, y: usize| [(10 * x) as u8, (20 * y) as u8, (x + y) as u8];
    let expected = RgbImage::new(w, h, (0..h).flat_map(|y| (0..w).flat_map(move |x| rgb_of(x, y))).collect()).unwrap();
    for (enc, ch, order) in
        [("rgb8", 3, [0, 1, 2, 9]), ("bgr8", 3, [2, 1, 0, 9]), ("rgba8", 4, [0, 1, 2, 9]), ("bgra8", 4, [2, 1, 0, 9])]
    {
        // A padded step (2 spare bytes per row) must be skipped.
        let v = image_message(enc, ch, w, h, w * ch + 2, |x, y, c| if c == 3 { 255 } else { rgb_of(x, y)[order[c]] });
        assert_eq!(image(&v).unwrap(), expected, "{enc}");
    }
    let mono = image(&image_message("mono8", 1, w, h, w, |x, _, _| x as u8)).unwrap();
    assert_eq!(mono.pixel(3, 1), [3, 3, 3]);
    let err = image(&image_message("16UC1", 2, w, h, 2 * w, |_, _, _| 0)).unwrap_err().to_string();
    assert!(err.contains("16UC1"), "{err}");
    // A header that claims more rows than the data holds.
    let Value::Record(mut fields) = image_message("rgb8", 3, w, h, 3 * w, |_, _, _| 0) else { unreachable!() };
    fields.iter_mut().find(|(n, _)| n == "height").unwrap().1 = Value::UInt(10);
    let err = image(&Value::Record(fields)).unwrap_err().to_string();
    assert!(err.contains("does not fit"), "{err}");
}

#[test]
fn compressed_jpeg_and_png_decode() {
    let (w, h) = (32u16, 16u16);
    let rgb: Vec<u8> =
        (0..h as usize * w as usize).flat_map(|i| [((i % 32) * 8) as u8, 128, ((i / 32) * 16) as u8]).collect();
    let mut jpeg = vec![];
    jpeg_encoder::Encoder::new(&mut jpeg, 95).encode(&rgb, w, h, jpeg_encoder::ColorType::Rgb).unwrap();
    let v = Value::record([
        ("header", header(0, "c")),
        ("format", Value::Str("jpeg".into())),
        ("data", Value::Bytes(jpeg)),
    ]);
    let decoded = compressed_image(&v).unwrap();
    assert_eq!((decoded.width, decoded.height), (32, 16));
    let worst = decoded.rgb.iter().zip(&rgb).map(|(a, b)| (*a as i32 - *b as i32).abs()).max().unwrap();
    assert!(worst <= 24, "JPEG at quality 95 stays close: worst {worst}");
    let mut png_bytes = vec![];
    {
        let mut e = png::Encoder::new(&mut png_bytes, w as u32, h as u32);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        e.write_header().unwrap().write_image_data(&rgb).unwrap();
    }
    let v = Value::record([
        ("header", header(0, "c")),
        ("format", Value::Str("png".into())),
        ("data", Value::Bytes(png_bytes)),
    ]);
    assert_eq!(compressed_image(&v).unwrap().rgb, rgb, "PNG is lossless");
    let garbage = Value::record([
        ("header", header(0, "c")),
        ("format", Value::Str("bmp".into())),
        ("data", Value::Bytes(vec![1, 2, 3])),
    ]);
    assert!(compressed_image(&garbage).unwrap_err().to_string().contains("neither JPEG nor PNG"));
}

#[test]
fn point_clouds_read_xyz_at_any_offset_and_width() {
    // A cloud of float64 x, y, z behind an intensity field, in a 40-byte point step, 2 rows.
    let field = |name: &str, offset: u64, datatype: u64| {
        Value::record([
            ("name", Value::Str(name.into())),
            ("offset", Value::UInt(offset)),
            ("datatype", Value::UInt(datatype)),
            ("count", Value::UInt(1)),
        ])
    };
    let points: Vec<[f64; 3]> = (0..6).map(|i| [i as f64, -2.0 * i as f64, 0.5]).collect();
    let mut data = vec![];
    for p in &points {
        let mut rec = vec![0u8; 40];
        rec[0..4].copy_from_slice(&7.0f32.to_le_bytes());
        for (k, c) in p.iter().enumerate() {
            rec[8 + 8 * k..16 + 8 * k].copy_from_slice(&c.to_le_bytes());
        }
        data.extend(rec);
    }
    let cloud = |point_step: u64, fields: Vec<Value>| {
        Value::record([
            ("header", header(0, "lidar")),
            ("height", Value::UInt(2)),
            ("width", Value::UInt(3)),
            ("fields", Value::List(fields)),
            ("is_bigendian", Value::Bool(false)),
            ("point_step", Value::UInt(point_step)),
            ("row_step", Value::UInt(3 * point_step)),
            ("data", Value::Bytes(data.clone())),
            ("is_dense", Value::Bool(true)),
        ])
    };
    let good = cloud(40, vec![field("intensity", 0, 7), field("x", 8, 8), field("y", 16, 8), field("z", 24, 8)]);
    assert_eq!(point_cloud(&good).unwrap(), points);
    let bad = cloud(20, vec![field("x", 8, 8), field("y", 16, 8), field("z", 24, 8)]);
    let err = point_cloud(&bad).unwrap_err().to_string();
    assert!(err.contains("does not fit the point step"), "{err}");
    // Our writer's float32 clouds read back.
    let ours = point_cloud_value(0, "l", &[[1.0, 2.0, 3.0], [f32::NAN, 0.0, 0.0], [-1.0, 0.5, 0.25]]);
    assert_eq!(point_cloud(&ours).unwrap(), vec![[1.0, 2.0, 3.0], [-1.0, 0.5, 0.25]], "non-finite points dropped");
}

#[test]
fn grid_maps_follow_grid_maps_convention() {
    // 3 × 2 cells, value = 10 i + j; grid_map's (row, column) = (nx−1−i, ny−1−j), column-major.
    let (nx, ny) = (3, 2);
    let values: Vec<f32> = (0..nx * ny).map(|k| (10 * (k % nx) + k / nx) as f32).collect();
    let g = GridLayers {
        stamp_ns: 5,
        frame: "odom",
        size: [nx, ny],
        resolution_m: 0.5,
        origin_m: [10.0, 20.0],
        z_m: 1.0,
        layers: vec![("cost", &values)],
    };
    let v = grid_map_value(&g).unwrap();
    let t = MessageType::new("grid_map_msgs/GridMap").unwrap();
    let back =
        salon_io::wire::decode(&t.encode(&v).unwrap(), t.root(), t.registry(), salon_io::wire::Wire::Cdr).unwrap();
    let flat: Vec<f64> =
        back.list_at("data").unwrap()[0].list_at("data").unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    // k = 0 is row 0, column 0: i = 2, j = 1 → 21; k = 1: i = 1, j = 1 → 11; k = 3: i = 2, j = 0 → 20.
    assert_eq!(flat, vec![21.0, 11.0, 1.0, 20.0, 10.0, 0.0]);
    assert_eq!(back.f64_at("info.pose.position.x").unwrap(), 10.75);
    assert_eq!(back.f64_at("info.length_y").unwrap(), 1.0);
    assert_eq!(grid_map_layer(&back, "cost").unwrap(), values);
    let occupancy = occupancy_value(&g, &[0.0, 0.5, 2.0, 0.25, 0.1, 1.0], &[true, true, true, false, true, true], 1.0);
    assert_eq!(occupancy.bytes_at("data").unwrap(), &[0, 50, 100, (-1i8) as u8, 10, 100]);
}
