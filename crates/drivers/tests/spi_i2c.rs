//! MCP3008 (SPI) and TLE493D-W2B6 (I²C) at register level, against
//! `embedded-hal-mock` expectations and small fake devices. No test
//! touches a real /dev node.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use ctcr_devices::testing::drain_until;
use ctcr_devices::{DeviceError, Sensor, SensorSample};
use ctcr_drivers::mcp3008::{self, Mcp3008, Mcp3008Config, Mcp3008Error};
use ctcr_drivers::polled::{HostClock, Poll, PolledDevice};
use ctcr_drivers::tle493d::{
    self, bus_parity_bit, config_parity_bit, config_value, fuse_parity_bit, mod1_value,
    sign_extend_12, Frame, FrameProblem, Mode, Tle493d, Tle493dConfig,
};
use embedded_hal::i2c::{self, NoAcknowledgeSource};
use embedded_hal::spi;
use embedded_hal_mock::eh1::i2c::{Mock as I2cMock, Transaction as I2cTx};
use embedded_hal_mock::eh1::spi::{Mock as SpiMock, Transaction as SpiTx};

/// A clock that returns 0, 1, 2, … on successive calls.
fn counting_clock() -> HostClock {
    let n = Arc::new(AtomicU64::new(0));
    Arc::new(move || n.fetch_add(1, Ordering::SeqCst) as f64)
}

/// Drains `sensor` every 10 ms for `d` or until its stream fails.
fn drain_for(sensor: &mut impl Sensor, d: Duration) -> (Vec<SensorSample>, Option<DeviceError>) {
    drain_until(sensor, d, Duration::from_millis(10), |_| false)
}

/// Starts `sensor` and returns the error that ends its stream within 2 s,
/// before any sample.
fn stream_failure(sensor: &mut impl Sensor) -> DeviceError {
    sensor.start().unwrap();
    let (samples, err) = drain_for(sensor, Duration::from_secs(2));
    assert!(samples.is_empty());
    err.expect("an error")
}

// ---------------------------------------------------------------- MCP3008

/// An MCP3008 on `channel` with `vref` over a mock bus that expects one
/// transaction: `tx` out, `rx` back (`spi.done()` checks it took place).
fn adc_with_one_transfer(
    channel: u8,
    vref: f64,
    tx: [u8; 3],
    rx: [u8; 3],
) -> (SpiMock<u8>, Mcp3008<SpiMock<u8>>) {
    let expected = [
        SpiTx::transaction_start(),
        SpiTx::transfer_in_place(tx.to_vec(), rx.to_vec()),
        SpiTx::transaction_end(),
    ];
    let spi = SpiMock::new(&expected);
    let adc = Mcp3008::new(spi.clone(), channel, vref, "mock").unwrap();
    (spi, adc)
}

/// MCP3008 datasheet framing: start bit, SGL/DIFF = 1 and D2..D0 = the
/// channel in the second byte's high nibble, one don't-care byte.
#[test]
fn mcp3008_frames_each_channel_as_start_bit_single_ended_and_channel_bits() {
    for ch in 0..8u8 {
        let (mut spi, mut adc) =
            adc_with_one_transfer(ch, 3.3, [0x01, 0x80 | (ch << 4), 0x00], [0x00, 0x01, 0x23]);
        assert_eq!(adc.read_code().unwrap(), 0x123);
        spi.done();
    }
    assert_eq!(mcp3008::command(5).unwrap(), [0x01, 0xD0, 0x00]);
    assert_eq!(mcp3008::command(8), Err(Mcp3008Error::Channel(8)));
    let mut unused = SpiMock::<u8>::new(&[]);
    assert!(Mcp3008::new(unused.clone(), 8, 3.3, "mock").is_err());
    assert!(Mcp3008::new(unused.clone(), 0, 0.0, "mock").is_err());
    unused.done();
}

/// code = ((rx[1] & 3) << 8) | rx[2]; volts = code · Vref / 1024, at the
/// ends and the middle of the range; rx[1] bits 7..3 are don't-cares.
#[test]
fn mcp3008_code_and_volts_at_0_mid_and_1023() {
    let cases: [([u8; 3], u16); 4] = [
        ([0x00, 0x00, 0x00], 0),
        ([0x00, 0x02, 0x00], 512),
        ([0x00, 0x03, 0xFF], 1023),
        ([0xFF, 0xFB, 0xFF], 1023),
    ];
    for (rx, code) in cases {
        let (mut spi, mut adc) = adc_with_one_transfer(0, 3.3, [0x01, 0x80, 0x00], rx);
        let volts = adc.read_volts().unwrap();
        assert_eq!(mcp3008::decode(rx).unwrap(), code);
        assert!((volts - f64::from(code) * 3.3 / 1024.0).abs() < 1e-12);
        spi.done();
    }
    assert_eq!(mcp3008::code_to_volts(0, 3.3), 0.0);
    assert_eq!(mcp3008::code_to_volts(512, 3.3), 1.65);
    assert_eq!(mcp3008::code_to_volts(1023, 5.0), 5.0 * 1023.0 / 1024.0);
}

/// The null bit (rx[1] bit 2) reads 0 from a real MCP3008; all ones (a
/// floating MISO) is rejected, and a poll skips it instead of reporting
/// 1023.
#[test]
fn mcp3008_reply_with_the_null_bit_set_is_rejected() {
    assert!(matches!(
        mcp3008::decode([0xFF, 0xFF, 0xFF]),
        Err(Mcp3008Error::NullBit(_))
    ));
    let (mut spi, mut adc) = adc_with_one_transfer(0, 3.3, [0x01, 0x80, 0x00], [0xFF, 0xFF, 0xFF]);
    match adc.poll(&counting_clock()).unwrap() {
        Poll::Skipped(reason) => assert!(reason.contains("null bit"), "{reason}"),
        other => panic!("expected a skipped poll, got {other:?}"),
    }
    spi.done();
}

/// A poll is stamped at the transfer's midpoint on the host clock.
#[test]
fn mcp3008_poll_is_stamped_at_the_transfer_midpoint() {
    let (mut spi, mut adc) =
        adc_with_one_transfer(3, 2.048, [0x01, 0xB0, 0x00], [0x00, 0x01, 0x00]);
    // The counting clock reads 0 before and 1 after the transfer.
    match adc.poll(&counting_clock()).unwrap() {
        Poll::Sample(s) => {
            assert_eq!(s.time_s, 0.5);
            assert_eq!(s.values, vec![256.0 * 2.048 / 1024.0]);
        }
        other => panic!("expected a sample, got {other:?}"),
    }
    spi.done();
}

/// A fake MCP3008: answers a rising ramp, or floats MISO high, or fails.
#[derive(Clone, Copy, PartialEq)]
enum FakeAdc {
    Ramp(u16),
    Floating,
    Failing,
}

impl spi::ErrorType for FakeAdc {
    type Error = spi::ErrorKind;
}

impl spi::SpiDevice for FakeAdc {
    fn transaction(&mut self, ops: &mut [spi::Operation<'_, u8>]) -> Result<(), Self::Error> {
        for op in ops {
            let spi::Operation::TransferInPlace(buf) = op else {
                return Err(spi::ErrorKind::Other);
            };
            match self {
                FakeAdc::Ramp(code) => {
                    assert_eq!(buf[0], 0x01);
                    buf.copy_from_slice(&[0, (*code >> 8) as u8 & 3, *code as u8]);
                    *code = (*code + 1) % 1024;
                }
                FakeAdc::Floating => buf.fill(0xFF),
                FakeAdc::Failing => return Err(spi::ErrorKind::Other),
            }
        }
        Ok(())
    }
}

fn adc_config(period_s: f64) -> Mcp3008Config {
    Mcp3008Config {
        period_s,
        timeout_s: 0.3,
        ..Mcp3008Config::default()
    }
}

/// Polled sensor contract: a thread reads at the fixed period, samples
/// arrive in order, one per period, and `stop()` joins.
#[test]
fn mcp3008_sensor_polls_at_its_period_and_stops() {
    let mut sensor = mcp3008::sensor_on(
        FakeAdc::Ramp(100),
        &adc_config(0.005),
        counting_clock_wall(),
    )
    .unwrap();
    assert_eq!(sensor.columns(), vec!["value"]);
    sensor.start().unwrap();
    let (mut samples, err) = drain_for(&mut sensor, Duration::from_millis(400));
    sensor.stop().unwrap();
    assert!(err.is_none(), "{err:?}");
    // What was polled between the last drain and stop() is kept.
    samples.extend(sensor.drain().unwrap());
    // 0.4 s at 5 ms: 80 slots (+2 for the drain loop's last sleep); a
    // loaded machine may miss some.
    assert!((40..=84).contains(&samples.len()), "{}", samples.len());
    for (k, s) in samples.iter().enumerate() {
        let code = 100 + k as u16;
        assert_eq!(s.values, vec![f64::from(code) * 3.3 / 1024.0]);
    }
    assert!(samples.windows(2).all(|w| w[1].time_s > w[0].time_s));
    let stats = sensor.stats();
    assert_eq!(stats.samples as usize, samples.len());
    assert!(!sensor.is_running());
    // Stopped: nothing more arrives.
    std::thread::sleep(Duration::from_millis(30));
    assert!(sensor.drain().unwrap().is_empty());
}

fn counting_clock_wall() -> HostClock {
    ctcr_drivers::polled::unix_clock()
}

/// Contract: a bus that keeps failing ends the stream within timeout_s
/// with that failure.
#[test]
fn mcp3008_failing_bus_ends_the_stream_with_the_bus_error() {
    let mut sensor =
        mcp3008::sensor_on(FakeAdc::Failing, &adc_config(0.004), counting_clock_wall()).unwrap();
    let err = stream_failure(&mut sensor);
    assert!(matches!(err, DeviceError::Other { .. }), "{err}");
    assert!(err.to_string().contains("SPI transfer failed"), "{err}");
}

/// Contract: a floating MISO (null bit set on every reply) never yields a
/// value and ends the stream; the error names the null bit.
#[test]
fn mcp3008_floating_miso_times_out_naming_the_null_bit() {
    let mut sensor =
        mcp3008::sensor_on(FakeAdc::Floating, &adc_config(0.004), counting_clock_wall()).unwrap();
    let err = stream_failure(&mut sensor);
    assert!(matches!(err, DeviceError::Timeout { .. }), "{err}");
    assert!(err.to_string().contains("null bit"), "{err}");
}

// ---------------------------------------------------------------- TLE493D

/// Registers 0x07-0x10 after power-up (Infineon TLx493D library reset
/// values): XL/XH/YL/YH/ZL/ZH thresholds, 0x0D-0x0F, CONFIG.
const RESET_WAKE: [u8; 9] = [0x80, 0x7F, 0x80, 0x7F, 0x80, 0x7F, 0x38, 0x38, 0x38];

/// All 23 registers as read right after power-up.
fn reset_registers() -> Vec<u8> {
    let mut regs = vec![0u8; 23];
    regs[0x06] = 0x40 | 0x20; // FF, CF
    regs[0x07..0x10].copy_from_slice(&RESET_WAKE);
    regs[0x10] = 0x01;
    regs[0x11] = 0x80;
    regs
}

/// Odd parity computed independently of the driver: count the ones bit by
/// bit.
fn odd_parity(bytes: &[u8]) -> u8 {
    let mut ones = 0;
    for b in bytes {
        for i in 0..8 {
            ones += (b >> i) & 1;
        }
    }
    if ones % 2 == 0 {
        1
    } else {
        0
    }
}

/// Registers 0x00-0x06 for the given 12-bit fields, with the diag flags
/// `flags` (FF, CF, T, PD3, PD0) and frame counter `frm`, and a correct P.
fn frame_regs(b: [i16; 3], temp12: i16, flags: u8, frm: u8) -> [u8; 7] {
    let u = |v: i16| (v as u16) & 0x0FFF;
    let (bx, by, bz, t) = (u(b[0]), u(b[1]), u(b[2]), u(temp12));
    let mut r = [
        (bx >> 4) as u8,
        (by >> 4) as u8,
        (bz >> 4) as u8,
        (t >> 4) as u8,
        (((bx & 0xF) << 4) | (by & 0xF)) as u8,
        ((((t >> 2) & 0x3) << 6) | (bz & 0xF)) as u8,
        flags | (frm & 3),
    ];
    r[6] |= odd_parity(&r[..6]) << 7;
    r
}

const OK_FLAGS: u8 = 0x40 | 0x20 | 0x08 | 0x04; // FF, CF, PD3, PD0

/// TLE493D user manual: fields are 12-bit two's complement, MSBs in
/// 0x00-0x02 and the low nibbles in 0x04 (Bx, By) and 0x05 (Bz).
#[test]
fn tle493d_assembles_12_bit_twos_complement_at_minus_2048_plus_2047_and_0() {
    assert_eq!(sign_extend_12(0x800), -2048);
    assert_eq!(sign_extend_12(0x7FF), 2047);
    assert_eq!(sign_extend_12(0xFFF), -1);
    assert_eq!(sign_extend_12(0x000), 0);
    // Bx = -2048 (0x80, nibble 0), By = +2047 (0x7F, nibble F), Bz = 0.
    let raw = [0x80, 0x7F, 0x00, 0x49, 0x0F, 0x40, 0x00];
    let f = Frame::decode(raw);
    assert_eq!(f.b_lsb, [-2048, 2047, 0]);
    // Temperature 0x49 << 4 | 01 << 2 = 1172 LSB: (1172 - 1180) · 0.24 + 25.
    assert_eq!(f.temp_lsb, 1172);
    assert!((f.temperature_c() - 23.08).abs() < 1e-9);
    // Nibbles land in the right field: Bx low nibble from 0x04 bits 7..4.
    let f = Frame::decode([0x00, 0x00, 0xFF, 0, 0x10, 0x0E, 0]);
    assert_eq!(f.b_lsb, [1, 0, -2]);
}

/// 7.7 LSB/mT at full range, twice that with X2.
#[test]
fn tle493d_field_is_7_7_lsb_per_mt_and_doubled_in_x2() {
    let f = Frame::decode(frame_regs([77, -154, 0], 1180, OK_FLAGS, 0));
    let full = f.field_mt(false);
    assert!((full[0] - 10.0).abs() < 1e-12 && (full[1] + 20.0).abs() < 1e-12);
    let x2 = f.field_mt(true);
    assert!((x2[0] - 5.0).abs() < 1e-12 && (x2[1] + 10.0).abs() < 1e-12);
    assert_eq!(full[2], 0.0);
    assert!((f.temperature_c() - 25.0).abs() < 1e-12);
}

/// Odd parity: P over 0x00-0x05, FP over MOD1 bits 6..0 and PRD (MOD2
/// bits 7..5), CP over 0x07-0x0F without WA/TST/PH and CONFIG bits 7..1.
#[test]
fn tle493d_parity_bits_make_the_covered_ones_odd() {
    // No ones: the parity bit must be 1; one 1: it must be 0.
    assert_eq!(bus_parity_bit(&[0; 6]), 1);
    assert_eq!(bus_parity_bit(&[0x01, 0, 0, 0, 0, 0]), 0);
    assert_eq!(bus_parity_bit(&[0xFF, 0x01, 0, 0, 0, 0x80]), 1);
    // FP ignores MOD1 bit 7 and MOD2 bits 4..0.
    assert_eq!(fuse_parity_bit(0x15, 0x00), 0);
    assert_eq!(fuse_parity_bit(0x95, 0x1F), 0);
    assert_eq!(fuse_parity_bit(0x15, 0x20), 1);
    // CP ignores WA (0x0D.7), TST (0x0E.7:6), PH (0x0F.7:6) and CP itself.
    let mut wake = [0u8; 9];
    assert_eq!(config_parity_bit(&wake, 0x00), 1);
    assert_eq!(config_parity_bit(&wake, 0x01), 1);
    wake[6] = 0x80;
    wake[7] = 0xC0;
    wake[8] = 0xC0;
    assert_eq!(config_parity_bit(&wake, 0x00), 1);
    wake[8] = 0x01;
    assert_eq!(config_parity_bit(&wake, 0x00), 0);
    // The reset wake-up registers hold 33 covered ones.
    assert_eq!(config_parity_bit(&RESET_WAKE, 0x00), 0);
}

/// MOD1 = FP | IICadr | PR=1 | CA=0 | INT=1 | MODE, with odd FP: worked
/// out by hand for each address and mode.
#[test]
fn tle493d_mod1_and_config_values_for_each_mode() {
    // 0x35 (IICadr 00), MCM: 0b0001_0101 has 3 ones: FP = 0.
    assert_eq!(mod1_value(0x35, Mode::MasterControlled, 0), Some(0x15));
    // Fast: 0b0001_0111 has 4 ones: FP = 1.
    assert_eq!(mod1_value(0x35, Mode::Fast, 0), Some(0x97));
    // 0x22 (IICadr 01): 0b0011_0101 has 4 ones: FP = 1.
    assert_eq!(mod1_value(0x22, Mode::MasterControlled, 0), Some(0xB5));
    // 0x44 (IICadr 11), fast: 0b0111_0111 has 6 ones: FP = 1.
    assert_eq!(mod1_value(0x44, Mode::Fast, 0), Some(0xF7));
    assert_eq!(mod1_value(0x36, Mode::Fast, 0), None);
    // CONFIG, MCM: TRIG = 10 (0x20): 33 + 1 ones, CP = 1.
    assert_eq!(
        config_value(Mode::MasterControlled, false, &RESET_WAKE),
        0x21
    );
    // Fast: TRIG = 00: 33 ones, CP = 0; X2 adds a one: CP = 1.
    assert_eq!(config_value(Mode::Fast, false, &RESET_WAKE), 0x00);
    assert_eq!(config_value(Mode::Fast, true, &RESET_WAKE), 0x09);
}

/// Validity: P, T = 0, FF = CF = 1, and PD3 = PD0 = 1 outside fast mode.
#[test]
fn tle493d_diag_bits_reject_a_frame() {
    let good = frame_regs([10, 20, 30], 1180, OK_FLAGS, 1);
    assert_eq!(Frame::decode(good).problem(Mode::MasterControlled), None);
    let mut bad_p = good;
    bad_p[6] ^= 0x80;
    assert_eq!(
        Frame::decode(bad_p).problem(Mode::Fast),
        Some(FrameProblem::BusParity)
    );
    let mut flipped = good;
    flipped[2] ^= 0x04; // a data bit flipped on the bus
    assert_eq!(
        Frame::decode(flipped).problem(Mode::Fast),
        Some(FrameProblem::BusParity)
    );
    let cases = [
        (OK_FLAGS | 0x10, FrameProblem::TestMode),
        (OK_FLAGS & !0x40, FrameProblem::FuseParity),
        (OK_FLAGS & !0x20, FrameProblem::ConfigParity),
        (OK_FLAGS & !0x08, FrameProblem::Incomplete),
        (OK_FLAGS & !0x04, FrameProblem::Incomplete),
    ];
    for (flags, problem) in cases {
        let f = Frame::decode(frame_regs([10, 20, 30], 1180, flags, 1));
        assert_eq!(
            f.problem(Mode::MasterControlled),
            Some(problem),
            "{flags:#x}"
        );
    }
    // Fast mode does not need PD3/PD0.
    let f = Frame::decode(frame_regs([10, 20, 30], 1180, 0x60, 1));
    assert_eq!(f.problem(Mode::Fast), None);
}

/// FRM must advance between master-controlled reads; in fast mode a frame
/// is stale only when nothing changed.
#[test]
fn tle493d_frame_counter_detects_stale_frames() {
    let mut mock = I2cMock::new(&[]);
    let mut s = Tle493d::new(mock.clone(), 0x35, Mode::MasterControlled, false, "mock").unwrap();
    let f0 = Frame::decode(frame_regs([1, 2, 3], 1180, OK_FLAGS, 3));
    let f1 = Frame::decode(frame_regs([1, 2, 4], 1180, OK_FLAGS, 0));
    let f1_again = Frame::decode(frame_regs([5, 2, 4], 1180, OK_FLAGS, 0));
    assert!(s.accept(f0).is_ok());
    // 3 → 0 wraps forward: a new conversion.
    assert!(s.accept(f1).is_ok());
    // Same counter, even with other data: the trigger was lost.
    assert_eq!(s.accept(f1_again), Err(FrameProblem::Stale));
    mock.done();

    let mut mock = I2cMock::new(&[]);
    let mut s = Tle493d::new(mock.clone(), 0x35, Mode::Fast, false, "mock").unwrap();
    assert!(s.accept(f1).is_ok());
    assert!(s.accept(f1_again).is_ok());
    assert_eq!(s.accept(f1_again), Err(FrameProblem::Stale));
    mock.done();
    let mut unused = I2cMock::new(&[]);
    assert!(Tle493d::new(unused.clone(), 0x36, Mode::Fast, false, "mock").is_err());
    unused.done();
}

/// Start-up: write MOD1 (one-byte read protocol), read all 23 registers,
/// write CONFIG with a CP that covers the registers read back; then a
/// priming read; then each poll reads 0x00-0x06 and is stamped at the end
/// of the previous read (when master-controlled mode triggered it).
#[test]
fn tle493d_configures_primes_and_polls_in_master_controlled_mode() {
    let a = 0x35;
    let f0 = frame_regs([0, 0, 0], 1180, OK_FLAGS, 0);
    let f1 = frame_regs([77, 0, -77], 1180, OK_FLAGS, 1);
    let f1_stale = frame_regs([77, 0, -77], 1180, OK_FLAGS, 1);
    let expected = [
        I2cTx::write(a, vec![0x11, 0x15]),
        I2cTx::read(a, reset_registers()),
        I2cTx::write(a, vec![0x10, 0x21]),
        I2cTx::read(a, f0.to_vec()),
        I2cTx::read(a, f1.to_vec()),
        I2cTx::read(a, f1_stale.to_vec()),
        I2cTx::read(a, vec![0; 7])
            .with_error(i2c::ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)),
    ];
    let mut mock = I2cMock::new(&expected);
    let mut s = Tle493d::new(mock.clone(), a, Mode::MasterControlled, false, "mock").unwrap();
    let clock = counting_clock();
    // prepare: the priming read ends at clock 0.
    s.prepare(&clock).unwrap();
    // poll 1 reads between clock 1 and 2: stamped at 0.
    match s.poll(&clock).unwrap() {
        Poll::Sample(sample) => {
            assert_eq!(sample.time_s, 0.0);
            assert_eq!(sample.values, vec![10.0, 0.0, -10.0]);
        }
        other => panic!("expected a sample, got {other:?}"),
    }
    // poll 2: FRM did not advance.
    match s.poll(&clock).unwrap() {
        Poll::Skipped(reason) => assert!(reason.contains("stale"), "{reason}"),
        other => panic!("expected a stale frame, got {other:?}"),
    }
    // poll 3: no acknowledge is a disconnection.
    let err = s.poll(&clock).unwrap_err();
    assert!(matches!(err, DeviceError::Disconnected { .. }), "{err}");
    mock.done();
}

/// FP covers MOD2's PRD: when the sensor reports a non-reset PRD, MOD1 is
/// written again with the corrected FP. Fast-mode polls are stamped at
/// the read's midpoint.
#[test]
fn tle493d_rewrites_mod1_when_prd_is_not_at_reset_and_stamps_fast_reads_at_midpoint() {
    let a = 0x35;
    let mut regs = reset_registers();
    regs[0x13] = 0x20; // PRD = 001
    let f = frame_regs([7, 7, 7], 1180, 0x60, 2);
    let expected = [
        I2cTx::write(a, vec![0x11, 0x97]),
        I2cTx::read(a, regs),
        // 0x17 has 4 ones, plus PRD's one: FP = 0.
        I2cTx::write(a, vec![0x11, 0x17]),
        I2cTx::write(a, vec![0x10, 0x00]),
        I2cTx::read(a, f.to_vec()),
        I2cTx::read(a, frame_regs([8, 7, 7], 1180, 0x60, 2).to_vec()),
    ];
    let mut mock = I2cMock::new(&expected);
    let mut s = Tle493d::new(mock.clone(), a, Mode::Fast, false, "mock").unwrap();
    let clock = counting_clock();
    s.prepare(&clock).unwrap();
    match s.poll(&clock).unwrap() {
        Poll::Sample(sample) => assert_eq!(sample.time_s, 1.5),
        other => panic!("expected a sample, got {other:?}"),
    }
    mock.done();
}

/// A sensor that rejected the configuration (CF = 0 on the priming read)
/// makes start fail with a clear refusal.
#[test]
fn tle493d_configuration_parity_rejected_fails_prepare() {
    let a = 0x22;
    let expected = [
        I2cTx::write(a, vec![0x11, 0xB5]),
        I2cTx::read(a, reset_registers()),
        I2cTx::write(a, vec![0x10, 0x21]),
        I2cTx::read(a, frame_regs([0, 0, 0], 1180, 0x40 | 0x0C, 0).to_vec()),
    ];
    let mut mock = I2cMock::new(&expected);
    let mut s = Tle493d::new(mock.clone(), a, Mode::MasterControlled, false, "mock").unwrap();
    let err = s.prepare(&counting_clock()).unwrap_err();
    assert!(matches!(err, DeviceError::Refused { .. }), "{err}");
    assert!(err.to_string().contains("configuration"), "{err}");
    mock.done();
}

/// A fake TLE493D in master-controlled mode: each read returns the
/// conversion the previous read triggered (FRM + 1), unless `stuck`.
struct FakeTle {
    frm: u8,
    stuck: bool,
    reads: u32,
}

impl i2c::ErrorType for FakeTle {
    type Error = i2c::ErrorKind;
}

impl i2c::I2c for FakeTle {
    fn transaction(
        &mut self,
        address: u8,
        ops: &mut [i2c::Operation<'_>],
    ) -> Result<(), Self::Error> {
        if address != 0x35 {
            return Err(i2c::ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
        }
        for op in ops {
            match op {
                i2c::Operation::Write(_) => {}
                i2c::Operation::Read(buf) if buf.len() == 23 => {
                    buf.copy_from_slice(&reset_registers())
                }
                i2c::Operation::Read(buf) => {
                    let b = (self.reads % 100) as i16;
                    buf.copy_from_slice(&frame_regs([b, -b, 2 * b], 1180, OK_FLAGS, self.frm));
                    self.reads += 1;
                    if !self.stuck {
                        self.frm = (self.frm + 1) % 4;
                    }
                }
            }
        }
        Ok(())
    }
}

fn tle_config() -> Tle493dConfig {
    Tle493dConfig {
        period_s: 0.01,
        timeout_s: 0.3,
        ..Tle493dConfig::default()
    }
}

/// Polled sensor contract for the Hall sensor: columns bx_mT,by_mT,bz_mT;
/// samples in mT, in order, from the thread; stop joins.
#[test]
fn tle493d_sensor_streams_fields_in_mt() {
    let fake = FakeTle {
        frm: 0,
        stuck: false,
        reads: 0,
    };
    let mut sensor = tle493d::sensor_on(fake, &tle_config(), counting_clock_wall()).unwrap();
    assert_eq!(sensor.columns(), vec!["bx_mT", "by_mT", "bz_mT"]);
    sensor.start().unwrap();
    let (samples, err) = drain_for(&mut sensor, Duration::from_millis(300));
    sensor.stop().unwrap();
    assert!(err.is_none(), "{err:?}");
    assert!(samples.len() >= 10, "{}", samples.len());
    // The priming read returned b = 0; the k-th poll b = k.
    for (k, s) in samples.iter().enumerate() {
        let b = (k + 1) as f64;
        assert_eq!(s.values, vec![b / 7.7, -b / 7.7, 2.0 * b / 7.7]);
    }
    assert_eq!(sensor.stats().skipped, 0);
}

/// Contract: a sensor whose frame counter never advances delivers no
/// sample and times out naming the stale frames.
#[test]
fn tle493d_stuck_frame_counter_times_out_as_stale() {
    let fake = FakeTle {
        frm: 0,
        stuck: true,
        reads: 0,
    };
    let mut sensor = tle493d::sensor_on(fake, &tle_config(), counting_clock_wall()).unwrap();
    let err = stream_failure(&mut sensor);
    assert!(matches!(err, DeviceError::Timeout { .. }), "{err}");
    assert!(err.to_string().contains("stale"), "{err}");
}

/// Config keys of bench.toml; unknown keys and bad addresses are refused.
#[test]
fn config_tables_parse_and_refuse_bad_values() {
    let m: Mcp3008Config = toml::from_str("driver = \"mcp3008\"\nchannel = 2\n").unwrap();
    assert_eq!(
        (m.spi.as_str(), m.channel, m.vref_v, m.spi_hz, m.period_s),
        ("/dev/spidev0.0", 2, 3.3, 1_000_000, 0.004)
    );
    assert!(toml::from_str::<Mcp3008Config>("driver = \"mcp3008\"\nvref = 5.0\n").is_err());
    let t: Tle493dConfig =
        toml::from_str("driver = \"tle493d\"\naddress = 0x44\nmode = \"fast\"\n").unwrap();
    assert_eq!(
        (t.i2c.as_str(), t.address, t.mode, t.period_s),
        ("/dev/i2c-1", 0x44, Mode::Fast, 0.032)
    );
    let bad = Tle493dConfig {
        address: 0x36,
        ..Tle493dConfig::default()
    };
    let fake = FakeTle {
        frm: 0,
        stuck: false,
        reads: 0,
    };
    let err = tle493d::sensor_on(fake, &bad, counting_clock_wall())
        .err()
        .unwrap();
    assert!(err.to_string().contains("0x36"), "{err}");
    let bad = Mcp3008Config {
        channel: 9,
        ..Mcp3008Config::default()
    };
    let err = mcp3008::sensor_on(FakeAdc::Ramp(0), &bad, counting_clock_wall())
        .err()
        .unwrap();
    assert!(err.to_string().contains("channels 0-7"), "{err}");
}
