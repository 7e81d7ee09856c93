#include "w2r_controller.h"

#include <string.h>

#include "w2r_units.h"

// The HIL charges each section's AVR cycles (bench/bench_avr_cycles.py
// measures them) to its virtual clock, so a slow pass delays the outputs
// there as on the board; on the robot the hook is nothing at all.
#ifdef W2R_HIL_COST
extern "C" void w2r_hil_cost(uint8_t section);
#define W2R_COST(section) w2r_hil_cost(section)
#else
#define W2R_COST(section) ((void)0)
#endif

namespace w2r {

static_assert(proto::IDENTIFY_SIZE <= TxLink::QUEUED_PAYLOAD && proto::EVENT_SIZE <= TxLink::QUEUED_PAYLOAD &&
                  proto::ACK_SIZE <= TxLink::QUEUED_PAYLOAD && proto::PARAM_SIZE <= TxLink::QUEUED_PAYLOAD &&
                  proto::WIFI_SIZE <= TxLink::QUEUED_PAYLOAD,
              "every queued device frame must fit a TxLink slot");

Controller::Controller(Board& b)
    : b_(b), last_sample_us_(0), imu_seen_(false), last_rx_us_(0), rx_errors_(0), req_mode_(gait::INITIAL_MODE), resume_mode_(gait::MODE_STOP),
      last_host_us_(0), host_seen_(false), wifi_state_(proto::WIFI_OFF), wifi_rssi_(0), wifi_cfg_(0), via_wifi_(false), program_(PROGRAM_WAITING), program_step_(0), mode_ms_(0),
      telem_pending_(false) {
    memset(&raw_, 0, sizeof raw_);
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
        counts_[i] = 0;
        motor_[i].attach(i);
        pid_[i].configure(params_.pid(i), cfg::LEGS[i]);
    }
    est_.set_tau(params_.tau_s());
#ifndef W2R_NO_FIELD
    param_source_ = proto::PARAMS_FROM_SPEC;
    bench_ = false;
    pulse_leg_ = -1;
#endif
}

void Controller::setup() {
    uint32_t now = b_.micros();
    clock_.start(now);
    // Motors stay in standby until we know the IMU is there.
    Motor::enable(b_, false);
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) motor_[i].drive(b_, 0);
#ifndef W2R_NO_FIELD
    field_setup();  // the saved parameters, before anything uses them
#endif
    if (b_.watchdog_streak() >= WATCHDOG_GIVE_UP) {
        // Not touched again (it hung the last starts or passes): stopped,
        // said in telemetry; clear_fault tries it once more.
        safety_.trip(proto::FAULT_IMU_ABSENT);
    } else if (!imu_.begin(b_)) {
        safety_.trip(proto::FAULT_IMU_ABSENT);
    }
    // begin() waited for the chip's boot: the ticks and the IMU's time-out
    // start after it (the millisecond clock counts from the reset).
    now = b_.micros();
    clock_.update(now);
    last_sample_us_ = now;
    imu_seen_ = false;
    read_counts();
    gait_.start(clock_.ms(), counts_);
    if (!safety_.faulted()) {
        Motor::enable(b_, true);
        if (cfg::HOME_ENABLED && cfg::HOME_AT_START) start_homing(now);
    }
    // The program starts with modes.initial: now, or when start-up homing
    // ends (homing_step); a robot that faulted at start-up runs none.
    if (safety_.faulted()) {
        program_ = PROGRAM_ENDED;
    } else if (!homing_.active()) {
        program_begin(clock_.ms());
    }
    inner_.start(now, cfg::INNER_PERIOD_US);
    telem_.start(now, cfg::TELEMETRY_PERIOD_US);
    send_identify();
    tx_.pump(b_);
}

inline void Controller::read_counts() {
    // One critical section for both legs' 16-bit counters (this runs every
    // inner tick); the 32-bit counts are extended with interrupts on.
    // Written out per leg: as a loop, avr-gcc indexed and spilled.
    static_assert(cfg::LEG_COUNT == 2, "read_counts reads two legs");
    uint16_t r0, r1;
    {
        CriticalSection cs(b_);
        r0 = enc_[0].raw_locked();
        r1 = enc_[1].raw_locked();
    }
    counts_[0] = enc_[0].fold(r0);
    counts_[1] = enc_[1].fold(r1);
}

void Controller::loop() {
    b_.watchdog_kick();
    // One clock read for the pass's work and one at its end (its length):
    // each read is ~50 cycles on the robot, and reading again after the
    // poll and after the outer step bought nothing the controller uses.
    // The sample's time is the pass's start (the poll before the burst is
    // the same work every sample, so the measured intervals are too), and
    // a tick that falls due during an outer step runs in the next pass,
    // tens of microseconds later. The HIL's clock stands still within a
    // pass: there all reads were equal anyway.
    W2R_COST(0);  // the pass itself: clock reads, INT1 poll, TX pump
    const uint32_t start = b_.micros();
    clock_.update(start);
    service_rx();
    ImuRaw raw;
    const bool outer = imu_.poll(b_, raw, start);
    if (outer) {
        W2R_COST(1);  // the sample's burst read and the outer step, before the gait's targets
        outer_step(start, raw);
        // INT1 found dead: say so at once (identify carries the pacing);
        // a full queue tries again at the next sample.
        if (imu_.pacing_news() && send_identify()) imu_.pacing_reported();
    }
#ifndef W2R_NO_FIELD
    field_loop();
#endif
    if (inner_.due(start)) {
        W2R_COST(2);  // the PIDs' work, before their duties reach the pins
        inner_step(start);
    }
    if (telem_.due(start)) {
        // The previous period's frame never found room: it is lost.
        if (telem_pending_) tx_.count_drop();
        telem_pending_ = true;
    }
    tx_.pump(b_);
    // Not in a pass that ran the outer step: outer + inner + a telemetry
    // frame (its fill, encoding, CRC and copy into the ring, ~5700 cycles)
    // would overrun the 1 kHz tick on the AVR; the next pass, well under a
    // millisecond later, sends it.
    if (telem_pending_ && !outer && send_telemetry()) telem_pending_ = false;
    uint32_t end = b_.micros();
    stats_.record(end - start);
    if (!telem_pending_ && tx_.idle()) {
        // The only deadlines of an idle pass: both ticks (the gait's timers
        // are evaluated at IMU samples, the IMU time-out at the inner tick)
        // and the IMU driver's next look at STATUS_REG without its line.
        int32_t a = (int32_t)(inner_.next() - end), t = (int32_t)(telem_.next() - end);
        int32_t d = a < t ? a : t;
        if (imu_.present()) {
            int32_t c = imu_.check_in_us(end);
            if (c < d) d = c;
        }
        b_.idle_until(end + (uint32_t)(d > 0 ? d : 0));
    }
}

void Controller::outer_step(uint32_t now_us, const ImuRaw& raw) {
    raw_ = raw;
    // The measured interval since the previous sample (the first has none).
    uint32_t dt = imu_seen_ ? now_us - last_sample_us_ : cfg::OUTER_PERIOD_US;
    imu_seen_ = true;
    last_sample_us_ = now_us;
    est_.update(raw, dt);
    uint32_t now_ms = clock_.update(now_us);
    read_counts();
    program_step(now_ms);
    gait::Signals s;
    gait_.sense(est_.theta_cdeg(), est_.omega_cdps(), counts_, req_mode_, s);
    if (gait_.step(now_ms, s, counts_)) send_event();
}

void Controller::start_homing(uint32_t now_us) {
    read_counts();
    // The legs are the homing's until it ends: the gait waits in the stop state.
    if (req_mode_ != gait::MODE_STOP) resume_mode_ = req_mode_;
    req_mode_ = gait::MODE_STOP;
    if (gait_.state() != gait::STOP_STATE) {
        gait_.enter(gait::STOP_STATE, clock_.update(now_us), counts_);
        send_event();
    }
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) pid_[i].reset();
    homing_.start(now_us, counts_);
}

// Instead of the PIDs while homing: each leg at the homing duty until it
// stands still against its stop, where its count becomes the stop's angle.
// The stall watch stays out of it: standing still at the stop is the goal.
void Controller::homing_step(uint32_t now_us) {
    if (homing_.timed_out(now_us)) {
        homing_.abort();
        trip(proto::FAULT_HOMING_TIMEOUT, now_us);
        return;
    }
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
        bool done;
        int16_t d = homing_.step(i, now_us, counts_[i], done);
        motor_[i].drive(b_, d);
        if (done) {
            enc_[i].set(b_, cfg::LEGS[i].home_counts);
            counts_[i] = cfg::LEGS[i].home_counts;
        }
    }
    if (!homing_.active()) {
        // Hold one tolerance band off the stop, in the homed frame: holding
        // at the stop itself would push into its compliance for ever (the
        // integral winds up against it). Then the mode the start-up asked
        // for (modes.initial) if homing held it back.
        int32_t hold[cfg::LEG_COUNT];
        for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
            pid_[i].reset();
            const cfg::LegCfg& L = cfg::LEGS[i];
            hold[i] = L.home_counts + (cfg::HOME_DUTY_PWM < 0 ? L.tolerance_counts : -L.tolerance_counts);
        }
        gait_.rehold(hold);
        req_mode_ = resume_mode_;
        resume_mode_ = gait::MODE_STOP;
        if (program_ == PROGRAM_WAITING) program_begin(clock_.update(now_us));
    }
}

void Controller::program_begin(uint32_t now_ms) {
    mode_ms_ = now_ms;
    program_step_ = 0;
    program_ = gait::PROGRAM_COUNT > 0 ? PROGRAM_RUNNING : PROGRAM_ENDED;
}

// Before the gait engine's step, so a change's new mode is what this very
// step's guards see. Only the next change is looked at: they happen in order.
void Controller::program_step(uint32_t now_ms) {
    if (program_ != PROGRAM_RUNNING) return;
    gait::ModeSignals s;
    s.t_mode = (int32_t)(now_ms - mode_ms_);
    s.counters = gait_.counters();
    const gait::ModeChange& C = gait::PROGRAM[program_step_];
    if (!C.guard(s)) return;
    req_mode_ = C.mode;
    mode_ms_ = now_ms;
    if (++program_step_ == gait::PROGRAM_COUNT) program_ = PROGRAM_ENDED;
}

// The link watchdog (safety.link_timeout_s): armed by the first host frame,
// so a robot that never had a host runs on its own; after that, a host that
// goes quiet for the timeout stops the robot as any fault does.
void Controller::check_link(uint32_t now_us) {
    if (cfg::LINK_TIMEOUT_US == 0 || !host_seen_ || safety_.faulted()) return;
    if (now_us - last_host_us_ > cfg::LINK_TIMEOUT_US) trip(proto::FAULT_LINK_LOST, now_us);
}

void Controller::inner_step(uint32_t now_us) {
    read_counts();
    // The IMU time-out is armed by the first sample; before it the chip's
    // gyroscope turn-on is allowed for as well (a chip that never delivers
    // a sample still trips, that much later). The time test first: nearly
    // every tick stops at it (check_imu repeats it with the allowance).
    if (now_us - last_sample_us_ > cfg::IMU_TIMEOUT_US && !safety_.faulted() && imu_.present() &&
        safety_.check_imu(now_us, last_sample_us_, imu_seen_ ? 0 : Lsm6ds3::GYRO_TURN_ON_US)) {
        trip(proto::FAULT_IMU_TIMEOUT, now_us);
    }
    check_link(now_us);
    if (homing_.active() && !safety_.faulted()) return homing_step(now_us);
#ifndef W2R_NO_FIELD
    if (bench_ && !safety_.faulted()) return bench_step(now_us);
#endif
#if defined(__AVR__) && !defined(__AVR_ATmega328P__)
    // Written out per leg on the real target, as read_counts is: as a loop
    // avr-gcc kept the leg index and pointers on the stack and stepped them
    // (the 328P proxy, out of flash, keeps the loop).
    static_assert(cfg::LEG_COUNT == 2, "inner_step runs two legs");
    leg_step(0, now_us);
    leg_step(1, now_us);
#else
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) leg_step(i, now_us);
#endif
}

inline void Controller::leg_step(uint8_t i, uint32_t now_us) {
    if (safety_.faulted()) {
        motor_[i].drive(b_, 0);
        return;
    }
    int16_t d = pid_[i].update(gait_.target(i), counts_[i]);
    motor_[i].drive(b_, d);
#if defined(__AVR__) && !defined(__AVR_ATmega328P__)
    // The stall watch inlined with i a constant (inner_step writes the legs
    // out here): its Watch at a fixed address, where the call recomputed
    // &watch_[leg] (a multiply by 13) for the members it touched; the
    // inner step 1819 -> 1704 cycles (4809 simulation). Motor::write the
    // same way saved nothing there and cost 546 B.
    if (safety_.check_stall_at(i, d, pid_[i].output_limit(), counts_[i], gait_.target(i))) {
#else
    if (safety_.check_stall(i, d, pid_[i].output_limit(), counts_[i], gait_.target(i))) {
#endif
        trip(safety_.fault(), now_us);
    }
}

void Controller::trip(uint8_t fault, uint32_t now_us) {
    safety_.trip(fault);  // no-op when this very fault latched already
    homing_.abort();
#ifndef W2R_NO_FIELD
    pulse_leg_ = -1;  // the bench stays: clear-fault must not hand a miswired leg to its PID
#endif
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) {
        motor_[i].drive(b_, 0);
        pid_[i].reset();
    }
    Motor::enable(b_, false);
    req_mode_ = gait::MODE_STOP;
    resume_mode_ = gait::MODE_STOP;
    program_ = PROGRAM_ENDED;  // clear-fault does not restart it: the robot stays put
    if (gait_.state() != gait::STOP_STATE) {
        gait_.enter(gait::STOP_STATE, clock_.update(now_us), counts_);
        send_event();
    }
}

uint8_t Controller::clear_fault(uint32_t now_us) {
    if (!safety_.faulted()) return proto::ACK_OK;
    // An absent IMU may have been a loose connector: probe again, and keep
    // the fault if it is still not there.
    if (safety_.fault() == proto::FAULT_IMU_ABSENT && !imu_.begin(b_)) return proto::ACK_FAULT_ACTIVE;
    safety_.clear();
    last_sample_us_ = b_.micros();  // the IMU gets a whole time-out to speak again (after begin()'s wait)
    imu_seen_ = false;
    read_counts();
    for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) pid_[i].reset();
    // Re-enter the stop state so its HOLD targets are where the legs are
    // now, not where they were when the motors went off.
    gait_.enter(gait::STOP_STATE, clock_.update(now_us), counts_);
    send_event();
    Motor::enable(b_, true);
    return proto::ACK_OK;
}

void Controller::fill_telemetry(proto::Telemetry& m) {
    uint32_t now_ms = clock_.ms();
    m.t_ms = now_ms;
    m.mode = gait_.mode();
    m.req_mode = req_mode_;
    m.state = gait_.state();
    m.fault = safety_.fault();
    uint32_t ts = now_ms - gait_.entry_ms();
    m.t_state_ms = ts > 0xFFFFu ? 0xFFFFu : (uint16_t)ts;
    m.theta_cdeg = sat_i16(est_.theta_cdeg());
    m.turns = est_.turns();
    m.omega_ddps = est_.omega_ddps();
    m.front_cdeg = sat_i16(counts_to_cdeg(counts_[cfg::LEG_FRONT], cfg::LEGS[cfg::LEG_FRONT].cdeg_per_count_q16));
    m.rear_cdeg = sat_i16(counts_to_cdeg(counts_[cfg::LEG_REAR], cfg::LEGS[cfg::LEG_REAR].cdeg_per_count_q16));
    m.front_target_cdeg = gait_.target_cdeg(cfg::LEG_FRONT);
    m.rear_target_cdeg = gait_.target_cdeg(cfg::LEG_REAR);
    m.front_duty = motor_[cfg::LEG_FRONT].duty();
    m.rear_duty = motor_[cfg::LEG_REAR].duty();
    m.ax = raw_.accel[0];
    m.ay = raw_.accel[1];
    m.az = raw_.accel[2];
    m.gx = raw_.gyro[0];
    m.gy = raw_.gyro[1];
    m.gz = raw_.gyro[2];
    m.max_loop_us = stats_.peek_max_loop_us();
    m.overruns = inner_.overruns();
    m.dropped = tx_.dropped();
    m.rx_errors = rx_errors();
    uint32_t enc = 0;
    {
        CriticalSection cs(b_);
        for (uint8_t i = 0; i < cfg::LEG_COUNT; ++i) enc += enc_[i].errors_locked();
    }
    m.enc_errors = enc > 0xFFFFu ? 0xFFFFu : (uint16_t)enc;
    m.homed = homing_.status();
    // Counter fields are named by the spec; the generated setter knows them.
    proto::set_counters(m, gait_.counters());
}

bool Controller::send_telemetry() {
    const uint8_t frame = proto::HEADER_BYTES + proto::TELEMETRY_SIZE + proto::CRC_BYTES;
    // Check before encoding: a frame that cannot go out costs nothing.
    if (!tx_.idle() || b_.serial_room() < frame) return false;
    W2R_COST(3);  // fill, encode and CRC, before the frame's first byte
    proto::Telemetry m;
    memset(&m, 0, sizeof m);
    fill_telemetry(m);
    proto::encode(m, tx_.stream_payload());
    if (!tx_.stream(b_, proto::MSG_TELEMETRY, proto::TELEMETRY_SIZE)) return false;
    stats_.take_max_loop_us();
    return true;
}

void Controller::send_event() {
    proto::Event e;
    e.t_ms = gait_.entry_ms();
    e.from_state = gait_.from();
    e.to_state = gait_.state();
    e.req_mode = req_mode_;
    e.theta_cdeg = sat_i16(est_.theta_cdeg());
    uint8_t p[proto::EVENT_SIZE];
    tx_.enqueue(proto::MSG_EVENT, p, proto::encode(e, p));
}

bool Controller::send_identify() {
    proto::Identify m;
    m.fw_version = cfg::FW_VERSION;
    m.protocol_version = cfg::PROTOCOL_VERSION;
    m.spec_hash = cfg::SPEC_HASH;
    m.telemetry_hz = cfg::TELEMETRY_HZ;
    m.inner_hz = cfg::INNER_HZ;
    m.outer_hz = cfg::OUTER_HZ;
    m.reset_cause = b_.reset_cause();
    m.homed = homing_.status();
    m.bod = b_.bod_config();
    m.imu_pacing = imu_.polling() ? proto::IMU_PACING_POLLING : proto::IMU_PACING_INT1;
#ifndef W2R_NO_FIELD
    m.params = param_source_;
#else
    m.params = proto::PARAMS_FROM_SPEC;
#endif
    m.wifi = wifi_state_;
    m.rssi_dbm = wifi_rssi_;
    uint8_t p[proto::IDENTIFY_SIZE];
    return tx_.enqueue(proto::MSG_IDENTIFY, p, proto::encode(m, p));
}

uint16_t Controller::rx_errors() const {
    uint32_t n = (uint32_t)rx_errors_ + rx_.errors();
    return n > 0xFFFFu ? 0xFFFFu : (uint16_t)n;
}

}  // namespace w2r
