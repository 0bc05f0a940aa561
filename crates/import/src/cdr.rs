//! A small decoder of the OMG CDR (XCDR1) encoding ROS 2 uses on the wire and in bags, for the
//! message types `poco import rosbag2` reads.
//!
//! A message is a 4-byte encapsulation header (`00 01` little-endian, `00 00` big-endian, two
//! option bytes) followed by the fields in declaration order; each primitive is aligned to its
//! size (8 at most) counted from the end of the header; a string is a `u32` length including the
//! terminating NUL, then the bytes; a sequence is a `u32` count, then the elements; a fixed array
//! has no count. Every read is bounds-checked: a truncated or malformed message is an error,
//! never a panic, and no length field can make the decoder allocate more than the message holds.

/// A cursor over one CDR message.
pub(crate) struct Cdr<'a> {
    data: &'a [u8],
    /// Position in `data` (the encapsulation header included).
    pos: usize,
    little: bool,
}

/// The header `std_msgs/msg/Header`: a stamp and a frame id.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Header {
    /// The stamp, nanoseconds since the epoch (may be negative for odd clocks).
    pub stamp_ns: i64,
    /// The frame id.
    pub frame_id: String,
}

const HEADER: usize = 4;

impl<'a> Cdr<'a> {
    /// Starts reading a message: checks the encapsulation header.
    pub fn new(data: &'a [u8]) -> Result<Self, String> {
        if data.len() < HEADER {
            return Err(format!(
                "message of {} bytes has no CDR encapsulation header",
                data.len()
            ));
        }
        let little = match (data[0], data[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => {
                return Err(format!(
                    "encapsulation {a:#04x} {b:#04x} is not plain CDR (00 00 or 00 01)"
                ));
            }
        };
        Ok(Self {
            data,
            pos: HEADER,
            little,
        })
    }

    fn align(&mut self, n: usize) -> Result<(), String> {
        let offset = self.pos - HEADER;
        let pad = (n - offset % n) % n;
        self.take(pad).map(|_| ())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| {
                format!(
                    "message truncated: needs {n} more bytes at offset {} of {}",
                    self.pos,
                    self.data.len()
                )
            })?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], String> {
        self.align(N)?;
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N)?);
        if !self.little {
            b.reverse();
        }
        Ok(b)
    }

    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.fixed()?))
    }

    pub fn i32(&mut self) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.fixed()?))
    }

    pub fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.fixed()?))
    }

    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.fixed()?))
    }

    /// A sequence length, checked against what is left at `min_size` bytes per element, so a
    /// damaged count cannot make the caller allocate beyond the message.
    fn count(&mut self, min_size: usize) -> Result<usize, String> {
        let n = self.u32()? as usize;
        let left = self.data.len() - self.pos;
        if n.saturating_mul(min_size.max(1)) > left {
            return Err(format!(
                "sequence of {n} elements does not fit in the {left} bytes left"
            ));
        }
        Ok(n)
    }

    pub fn string(&mut self) -> Result<String, String> {
        let n = self.count(1)?;
        if n == 0 {
            // Some writers encode the empty string with length 0.
            return Ok(String::new());
        }
        let bytes = self.take(n)?;
        let (text, nul) = bytes.split_at(n - 1);
        if nul != [0] {
            return Err("string is not NUL-terminated".into());
        }
        String::from_utf8(text.to_vec()).map_err(|_| "string is not UTF-8".to_string())
    }

    pub fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.count(1)?;
        self.take(n)
    }

    pub fn f64_seq(&mut self) -> Result<Vec<f64>, String> {
        let n = self.count(8)?;
        if n > 0 {
            self.align(8)?;
        }
        (0..n).map(|_| self.f64()).collect()
    }

    pub fn f32_seq(&mut self) -> Result<Vec<f32>, String> {
        let n = self.count(4)?;
        (0..n).map(|_| self.f32()).collect()
    }

    pub fn string_seq(&mut self) -> Result<Vec<String>, String> {
        let n = self.count(4)?;
        (0..n).map(|_| self.string()).collect()
    }

    pub fn header(&mut self) -> Result<Header, String> {
        let sec = self.i32()?;
        let nanosec = self.u32()?;
        let frame_id = self.string()?;
        Ok(Header {
            stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec),
            frame_id,
        })
    }

    fn vec3(&mut self) -> Result<[f64; 3], String> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }
}

/// Only the header stamp of a message that starts with a `std_msgs/msg/Header` (the first pass
/// of the importer reads nothing else).
pub(crate) fn header_stamp(data: &[u8]) -> Result<i64, String> {
    let mut c = Cdr::new(data)?;
    let sec = c.i32()?;
    let nanosec = c.u32()?;
    Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PoseStamped {
    pub header: Header,
    pub position: [f64; 3],
    /// `(x, y, z, w)`.
    pub orientation: [f64; 4],
}

pub(crate) fn pose_stamped(data: &[u8]) -> Result<PoseStamped, String> {
    let mut c = Cdr::new(data)?;
    let header = c.header()?;
    let position = c.vec3()?;
    let orientation = [c.f64()?, c.f64()?, c.f64()?, c.f64()?];
    Ok(PoseStamped {
        header,
        position,
        orientation,
    })
}

/// `geometry_msgs/msg/WrenchStamped`: a header, then `geometry_msgs/msg/Wrench` (two
/// `Vector3` of float64: force, torque).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct WrenchStamped {
    pub header: Header,
    pub force: [f64; 3],
    pub torque: [f64; 3],
}

pub(crate) fn wrench_stamped(data: &[u8]) -> Result<WrenchStamped, String> {
    let mut c = Cdr::new(data)?;
    Ok(WrenchStamped {
        header: c.header()?,
        force: c.vec3()?,
        torque: c.vec3()?,
    })
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

pub(crate) fn joint_state(data: &[u8]) -> Result<JointState, String> {
    let mut c = Cdr::new(data)?;
    Ok(JointState {
        header: c.header()?,
        name: c.string_seq()?,
        position: c.f64_seq()?,
        velocity: c.f64_seq()?,
        effort: c.f64_seq()?,
    })
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

pub(crate) fn image(data: &[u8]) -> Result<Image<'_>, String> {
    let mut c = Cdr::new(data)?;
    let header = c.header()?;
    let height = c.u32()?;
    let width = c.u32()?;
    let encoding = c.string()?;
    let is_bigendian = c.u8()? != 0;
    let step = c.u32()?;
    let pixels = c.bytes()?;
    Ok(Image {
        header,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data: pixels,
    })
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct CompressedImage<'a> {
    pub format: String,
    pub data: &'a [u8],
}

pub(crate) fn compressed_image(data: &[u8]) -> Result<CompressedImage<'_>, String> {
    let mut c = Cdr::new(data)?;
    let _header = c.header()?;
    let format = c.string()?;
    let bytes = c.bytes()?;
    Ok(CompressedImage {
        format,
        data: bytes,
    })
}

/// One `sensor_msgs/msg/PointField`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

/// `PointField.FLOAT32`.
pub(crate) const FLOAT32: u8 = 7;

/// `sensor_msgs/msg/PointCloud2`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PointCloud2<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: &'a [u8],
}

pub(crate) fn point_cloud2(data: &[u8]) -> Result<PointCloud2<'_>, String> {
    let mut c = Cdr::new(data)?;
    let header = c.header()?;
    let height = c.u32()?;
    let width = c.u32()?;
    let n = c.count(13)?;
    let mut fields = Vec::with_capacity(n);
    for _ in 0..n {
        fields.push(PointField {
            name: c.string()?,
            offset: c.u32()?,
            datatype: c.u8()?,
            count: c.u32()?,
        });
    }
    let is_bigendian = c.u8()? != 0;
    let point_step = c.u32()?;
    let row_step = c.u32()?;
    let pixels = c.bytes()?;
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data: pixels,
    })
}

impl PointCloud2<'_> {
    /// Byte offset of a float32 field, or why it cannot be read.
    pub fn float_field(&self, name: &str) -> Result<Option<usize>, String> {
        match self.fields.iter().find(|f| f.name == name) {
            None => Ok(None),
            Some(f) if f.datatype != FLOAT32 => Err(format!(
                "field `{name}` has datatype {} (only FLOAT32 = 7 is read)",
                f.datatype
            )),
            Some(f) if f.offset as usize + 4 > self.point_step as usize => Err(format!(
                "field `{name}` at offset {} does not fit the point step {}",
                f.offset, self.point_step
            )),
            Some(f) => Ok(Some(f.offset as usize)),
        }
    }

    /// Points in the message (`height · width`), checked against the data size.
    pub fn point_count(&self) -> Result<usize, String> {
        if self.is_bigendian {
            return Err("big-endian point clouds are not supported".into());
        }
        let n = (self.height as usize).saturating_mul(self.width as usize);
        let step = self.point_step as usize;
        let row = self.row_step as usize;
        if step == 0 {
            return Err("point_step is 0".into());
        }
        if row < step.saturating_mul(self.width as usize)
            || self.data.len() < row.saturating_mul(self.height as usize)
        {
            return Err(format!(
                "data has {} bytes, {} rows of {} bytes ({} points of {}) do not fit",
                self.data.len(),
                self.height,
                self.row_step,
                self.width,
                self.point_step
            ));
        }
        Ok(n)
    }

    /// The float32 at `offset` of point `i` (row-major over height × width).
    pub fn float_at(&self, i: usize, offset: usize) -> f32 {
        let (r, c) = (i / self.width as usize, i % self.width as usize);
        let at = r * self.row_step as usize + c * self.point_step as usize + offset;
        let mut b = [0u8; 4];
        b.copy_from_slice(&self.data[at..at + 4]);
        f32::from_le_bytes(b)
    }
}

/// `std_msgs/msg/Float32MultiArray`: dimension sizes and the data.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Float32MultiArray {
    pub dims: Vec<(String, u32, u32)>,
    pub data_offset: u32,
    pub data: Vec<f32>,
}

pub(crate) fn float32_multi_array(data: &[u8]) -> Result<Float32MultiArray, String> {
    let mut c = Cdr::new(data)?;
    let n = c.count(12)?;
    let mut dims = Vec::with_capacity(n);
    for _ in 0..n {
        dims.push((c.string()?, c.u32()?, c.u32()?));
    }
    let data_offset = c.u32()?;
    let values = c.f32_seq()?;
    Ok(Float32MultiArray {
        dims,
        data_offset,
        data: values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little-endian writer for the tests, aligned like CDR.
    struct W(Vec<u8>);
    impl W {
        fn new() -> Self {
            Self(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        fn u32(&mut self, v: u32) -> &mut Self {
            self.align(4);
            self.0.extend(v.to_le_bytes());
            self
        }
        fn f64(&mut self, v: f64) -> &mut Self {
            self.align(8);
            self.0.extend(v.to_le_bytes());
            self
        }
        fn string(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.0.extend(s.as_bytes());
            self.0.push(0);
            self
        }
    }

    #[test]
    fn pose_stamped_decodes_with_alignment_after_the_frame_id() {
        let mut w = W::new();
        w.u32(5).u32(250).string("base");
        for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        let p = pose_stamped(&w.0).unwrap();
        assert_eq!(p.header.stamp_ns, 5_000_000_250);
        assert_eq!(p.header.frame_id, "base");
        assert_eq!(p.position, [1.0, 2.0, 3.0]);
        assert_eq!(p.orientation, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(header_stamp(&w.0).unwrap(), 5_000_000_250);
    }

    #[test]
    fn wrench_stamped_decodes_from_hand_built_bytes_in_both_byte_orders() {
        // Little-endian, as rosbags and rclcpp write it: header (sec 7, nanosec 5, frame
        // "ft_sensor": length 4 + 10 bytes, ending at offset 22 after the encapsulation, so the
        // first float64 needs 2 bytes of padding), then force and torque.
        let mut w = W::new();
        w.u32(7).u32(5).string("ft_sensor");
        for v in [1.5, -2.25, 9.81, 0.125, -0.5, 3.0e-3] {
            w.f64(v);
        }
        assert_eq!(w.0.len(), 4 + 8 + 4 + 10 + 2 + 48);
        let want = WrenchStamped {
            header: Header {
                stamp_ns: 7_000_000_005,
                frame_id: "ft_sensor".into(),
            },
            force: [1.5, -2.25, 9.81],
            torque: [0.125, -0.5, 3.0e-3],
        };
        assert_eq!(wrench_stamped(&w.0).unwrap(), want);
        assert_eq!(header_stamp(&w.0).unwrap(), 7_000_000_005);
        // The same message big-endian, byte by byte.
        let mut be = vec![0u8, 0, 0, 0];
        be.extend(7i32.to_be_bytes());
        be.extend(5u32.to_be_bytes());
        be.extend(10u32.to_be_bytes());
        be.extend(b"ft_sensor\0");
        be.extend([0u8; 2]);
        for v in [1.5f64, -2.25, 9.81, 0.125, -0.5, 3.0e-3] {
            be.extend(v.to_be_bytes());
        }
        assert_eq!(wrench_stamped(&be).unwrap(), want);
    }

    #[test]
    fn truncated_wrench_is_an_error_at_every_cut() {
        let mut w = W::new();
        w.u32(7).u32(5).string("ft_sensor");
        for v in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] {
            w.f64(v);
        }
        for cut in 0..w.0.len() {
            let e = wrench_stamped(&w.0[..cut]).unwrap_err();
            assert!(
                e.contains("truncated") || e.contains("header") || e.contains("does not fit"),
                "cut {cut}: {e}"
            );
        }
    }

    /// Decodes `data` as every type the importer reads, as the importer does (points read
    /// through `point_count` and `float_field`): may fail, must not panic.
    fn decode_all(data: &[u8]) {
        let _ = header_stamp(data);
        let _ = pose_stamped(data);
        let _ = wrench_stamped(data);
        let _ = joint_state(data);
        let _ = image(data);
        let _ = compressed_image(data);
        let _ = float32_multi_array(data);
        if let Ok(pc) = point_cloud2(data)
            && let Ok(n) = pc.point_count()
        {
            for name in ["x", "y", "z", "rgb"] {
                if let Ok(Some(o)) = pc.float_field(name) {
                    for i in 0..n.min(64) {
                        let _ = pc.float_at(i, o);
                    }
                }
            }
        }
    }

    #[test]
    fn mutated_messages_never_panic() {
        // A valid PointCloud2 (2 × 2 points, x y z at 0 4 8, step 16), JointState and
        // Float32MultiArray, then 20 000 mutations each: byte flips, truncations, u32 fields
        // overwritten with extreme values.
        let mut cloud = W::new();
        cloud.u32(1).u32(2).string("cam").u32(2).u32(2).u32(3);
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            cloud.string(name).u32(4 * k as u32);
            cloud.0.push(7);
            cloud.u32(1);
        }
        cloud.0.push(0);
        cloud.u32(16).u32(32).u32(64);
        cloud.0.extend((0..64).map(|i| i as u8));
        cloud.0.push(1);
        let mut joints = W::new();
        joints
            .u32(1)
            .u32(2)
            .string("")
            .u32(2)
            .string("a")
            .string("b");
        joints.u32(2).f64(0.5).f64(0.25).u32(0).u32(0);
        let mut array = W::new();
        array.u32(1).string("n").u32(3).u32(3).u32(0).u32(3);
        array.0.extend([0u8; 12]);
        let pc = point_cloud2(&cloud.0).unwrap();
        assert_eq!(pc.point_count(), Ok(4));
        assert_eq!(pc.float_field("z"), Ok(Some(8)));
        assert_eq!(joint_state(&joints.0).unwrap().position, [0.5, 0.25]);
        assert_eq!(float32_multi_array(&array.0).unwrap().data, [0.0; 3]);
        for base in [cloud.0, joints.0, array.0] {
            decode_all(&base);
            let mut state = 0x9E37_79B9_7F4A_7C15u64;
            let mut next = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            for _ in 0..20_000 {
                let mut m = base.clone();
                match next() % 3 {
                    0 => {
                        let i = (next() as usize) % m.len();
                        m[i] ^= 1 << (next() % 8);
                    }
                    1 => m.truncate((next() as usize) % m.len()),
                    _ => {
                        let i = 4 + (next() as usize) % (m.len() - 8) / 4 * 4;
                        let v =
                            [0u32, 1, 0xFFFF_FFFF, 0x8000_0000, 0x0001_0000][next() as usize % 5];
                        m[i..i + 4].copy_from_slice(&v.to_le_bytes());
                    }
                }
                decode_all(&m);
            }
        }
    }

    #[test]
    fn truncated_and_damaged_messages_are_errors() {
        let mut w = W::new();
        w.u32(5).u32(250).string("base").f64(1.0);
        let e = pose_stamped(&w.0).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
        // A sequence count far beyond the message.
        let mut w = W::new();
        w.u32(0).u32(0).string("").u32(u32::MAX);
        let e = joint_state(&w.0).unwrap_err();
        assert!(e.contains("does not fit"), "{e}");
        assert!(Cdr::new(&[1, 2]).is_err());
        assert!(Cdr::new(&[7, 7, 0, 0]).is_err());
    }
}
