//! Accessors for the four AEDAT 4 flatbuffer schemas (iniVation dv: `ioheader.fbs`,
//! `events.fbs`, `frame.fbs`, `imus.fbs`), written in the shape `flatc` generates for the
//! `flatbuffers` crate (no `flatc` here). Every buffer is checked by the crate's verifier
//! before any accessor runs, which is what makes the `unsafe` reads below sound.
#![allow(unsafe_code)]

use flatbuffers::{
    Follow, ForwardsUOffset, InvalidFlatbuffer, Push, PushAlignment, SimpleToVerifyInSlice, Table,
    VOffsetT, Vector, Verifiable, Verifier,
};

macro_rules! table {
    ($name:ident) => {
        #[derive(Copy, Clone, Debug)]
        pub(crate) struct $name<'a> {
            tab: Table<'a>,
        }
        impl<'a> Follow<'a> for $name<'a> {
            type Inner = $name<'a>;
            #[inline]
            unsafe fn follow(buf: &'a [u8], loc: usize) -> Self::Inner {
                // SAFETY: `loc` comes from a verified buffer (see module docs).
                Self {
                    tab: unsafe { Table::new(buf, loc) },
                }
            }
        }
    };
}

/// Reads a scalar field of a verified table.
macro_rules! scalar {
    ($fn:ident, $ty:ty, $vt:expr, $default:expr) => {
        #[inline]
        pub(crate) fn $fn(&self) -> $ty {
            // SAFETY: the table was verified, including this field's type and bounds.
            unsafe { self.tab.get::<$ty>($vt, Some($default)) }.unwrap_or($default)
        }
    };
}

table!(IoHeader);
impl<'a> IoHeader<'a> {
    pub const VT_COMPRESSION: VOffsetT = 4;
    pub const VT_FILE_DATA_POSITION: VOffsetT = 6;
    pub const VT_DESCRIPTION: VOffsetT = 8;
    scalar!(compression, i32, Self::VT_COMPRESSION, 0);
    scalar!(file_data_position, i64, Self::VT_FILE_DATA_POSITION, -1);
    pub(crate) fn description(&self) -> Option<&'a str> {
        // SAFETY: verified table.
        unsafe {
            self.tab
                .get::<ForwardsUOffset<&str>>(Self::VT_DESCRIPTION, None)
        }
    }
}
impl Verifiable for IoHeader<'_> {
    fn run_verifier(v: &mut Verifier<'_, '_>, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.visit_table(pos)?
            .visit_field::<i32>("compression", Self::VT_COMPRESSION, false)?
            .visit_field::<i64>("file_data_position", Self::VT_FILE_DATA_POSITION, false)?
            .visit_field::<ForwardsUOffset<&str>>("description", Self::VT_DESCRIPTION, false)?
            .finish();
        Ok(())
    }
}

/// `struct Event { t: int64; x: int16; y: int16; on: bool; }`: 16 bytes, aligned to 8.
#[repr(transparent)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub(crate) struct EventStruct(pub [u8; 16]);

impl EventStruct {
    pub(crate) fn new(t: i64, x: i16, y: i16, on: bool) -> Self {
        let mut b = [0u8; 16];
        b[0..8].copy_from_slice(&t.to_le_bytes());
        b[8..10].copy_from_slice(&x.to_le_bytes());
        b[10..12].copy_from_slice(&y.to_le_bytes());
        b[12] = u8::from(on);
        EventStruct(b)
    }
}
impl<'a> Follow<'a> for EventStruct {
    type Inner = &'a EventStruct;
    #[inline]
    unsafe fn follow(buf: &'a [u8], loc: usize) -> Self::Inner {
        // SAFETY: verified in-bounds; EventStruct is a byte array (alignment 1).
        unsafe { flatbuffers::follow_cast_ref::<EventStruct>(buf, loc) }
    }
}
impl<'a> Follow<'a> for &'a EventStruct {
    type Inner = &'a EventStruct;
    #[inline]
    unsafe fn follow(buf: &'a [u8], loc: usize) -> Self::Inner {
        // SAFETY: as above.
        unsafe { flatbuffers::follow_cast_ref::<EventStruct>(buf, loc) }
    }
}
impl Push for EventStruct {
    type Output = EventStruct;
    #[inline]
    unsafe fn push(&self, dst: &mut [u8], _written_len: usize) {
        dst.copy_from_slice(&self.0);
    }
    #[inline]
    fn alignment() -> PushAlignment {
        PushAlignment::new(8)
    }
}
impl Verifiable for EventStruct {
    #[inline]
    fn run_verifier(v: &mut Verifier<'_, '_>, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.in_buffer::<Self>(pos)
    }
}
impl SimpleToVerifyInSlice for EventStruct {}

table!(EventPacket);
impl<'a> EventPacket<'a> {
    pub const VT_ELEMENTS: VOffsetT = 4;
    /// The raw bytes of the element vector, 16 per event.
    pub(crate) fn element_bytes(&self) -> &'a [u8] {
        // SAFETY: verified table; the vector's length was checked against the buffer.
        unsafe {
            self.tab
                .get::<ForwardsUOffset<Vector<'a, EventStruct>>>(Self::VT_ELEMENTS, None)
        }
        .map_or(&[][..], |v| v.bytes())
    }
}
impl Verifiable for EventPacket<'_> {
    fn run_verifier(v: &mut Verifier<'_, '_>, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.visit_table(pos)?
            .visit_field::<ForwardsUOffset<Vector<'_, EventStruct>>>(
                "elements",
                Self::VT_ELEMENTS,
                false,
            )?
            .finish();
        Ok(())
    }
}

table!(FrameTable);
impl<'a> FrameTable<'a> {
    pub const VT_T: VOffsetT = 4;
    pub const VT_BEGIN_T: VOffsetT = 6;
    pub const VT_END_T: VOffsetT = 8;
    pub const VT_EXPOSURE_BEGIN_T: VOffsetT = 10;
    pub const VT_EXPOSURE_END_T: VOffsetT = 12;
    pub const VT_FORMAT: VOffsetT = 14;
    pub const VT_WIDTH: VOffsetT = 16;
    pub const VT_HEIGHT: VOffsetT = 18;
    pub const VT_OFFSET_X: VOffsetT = 20;
    pub const VT_OFFSET_Y: VOffsetT = 22;
    pub const VT_PIXELS: VOffsetT = 24;
    scalar!(t, i64, Self::VT_T, 0);
    scalar!(exposure_begin_t, i64, Self::VT_EXPOSURE_BEGIN_T, 0);
    scalar!(exposure_end_t, i64, Self::VT_EXPOSURE_END_T, 0);
    scalar!(format, i8, Self::VT_FORMAT, 0);
    scalar!(width, i16, Self::VT_WIDTH, 0);
    scalar!(height, i16, Self::VT_HEIGHT, 0);
    scalar!(offset_x, i16, Self::VT_OFFSET_X, 0);
    scalar!(offset_y, i16, Self::VT_OFFSET_Y, 0);
    pub(crate) fn pixels(&self) -> &'a [u8] {
        // SAFETY: verified table.
        unsafe {
            self.tab
                .get::<ForwardsUOffset<Vector<'a, u8>>>(Self::VT_PIXELS, None)
        }
        .map_or(&[][..], |v| v.bytes())
    }
}
impl Verifiable for FrameTable<'_> {
    fn run_verifier(v: &mut Verifier<'_, '_>, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.visit_table(pos)?
            .visit_field::<i64>("t", Self::VT_T, false)?
            .visit_field::<i64>("begin_t", Self::VT_BEGIN_T, false)?
            .visit_field::<i64>("end_t", Self::VT_END_T, false)?
            .visit_field::<i64>("exposure_begin_t", Self::VT_EXPOSURE_BEGIN_T, false)?
            .visit_field::<i64>("exposure_end_t", Self::VT_EXPOSURE_END_T, false)?
            .visit_field::<i8>("format", Self::VT_FORMAT, false)?
            .visit_field::<i16>("width", Self::VT_WIDTH, false)?
            .visit_field::<i16>("height", Self::VT_HEIGHT, false)?
            .visit_field::<i16>("offset_x", Self::VT_OFFSET_X, false)?
            .visit_field::<i16>("offset_y", Self::VT_OFFSET_Y, false)?
            .visit_field::<ForwardsUOffset<Vector<'_, u8>>>("pixels", Self::VT_PIXELS, false)?
            .finish();
        Ok(())
    }
}

table!(ImuTable);
impl ImuTable<'_> {
    pub const VT_T: VOffsetT = 4;
    /// accelerometer x, y, z then gyroscope x, y, z (magnetometer follows at 20-24).
    pub const VT_ACC: [VOffsetT; 3] = [8, 10, 12];
    pub const VT_GYRO: [VOffsetT; 3] = [14, 16, 18];
    scalar!(t, i64, Self::VT_T, 0);
    pub(crate) fn f(&self, vt: VOffsetT) -> f32 {
        // SAFETY: verified table.
        unsafe { self.tab.get::<f32>(vt, Some(0.0)) }.unwrap_or(0.0)
    }
}
impl Verifiable for ImuTable<'_> {
    fn run_verifier(v: &mut Verifier<'_, '_>, pos: usize) -> Result<(), InvalidFlatbuffer> {
        let mut t = v
            .visit_table(pos)?
            .visit_field::<i64>("t", Self::VT_T, false)?;
        for vt in [6, 8, 10, 12, 14, 16, 18, 20, 22, 24] {
            t = t.visit_field::<f32>("value", vt, false)?;
        }
        t.finish();
        Ok(())
    }
}

table!(ImuPacket);
impl<'a> ImuPacket<'a> {
    pub const VT_ELEMENTS: VOffsetT = 4;
    pub(crate) fn elements(&self) -> Option<Vector<'a, ForwardsUOffset<ImuTable<'a>>>> {
        // SAFETY: verified table.
        unsafe {
            self.tab
                .get::<ForwardsUOffset<Vector<'a, ForwardsUOffset<ImuTable<'a>>>>>(
                    Self::VT_ELEMENTS,
                    None,
                )
        }
    }
}
impl Verifiable for ImuPacket<'_> {
    fn run_verifier(v: &mut Verifier<'_, '_>, pos: usize) -> Result<(), InvalidFlatbuffer> {
        v.visit_table(pos)?
            .visit_field::<ForwardsUOffset<Vector<'_, ForwardsUOffset<ImuTable<'_>>>>>(
                "elements",
                Self::VT_ELEMENTS,
                false,
            )?
            .finish();
        Ok(())
    }
}
