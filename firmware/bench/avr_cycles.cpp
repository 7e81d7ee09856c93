// Cycle benchmark of the control work on the ATmega328P proxy (16 MHz),
// run under simavr by bench/bench_avr_cycles.py. It drives the real
// w2r::Controller through a board that uses the real Arduino core for pins
// and the real SPI peripheral for bus time, with a tiny LSM6DS3 register
// model deciding what the reads return. TIMER1 runs at clk/1; each section
// runs with interrupts off and is timed from TCNT1 (TOV1 extends it).
// Results go out on the UART as "W2R <name> <count> <min> <mean> <max>".
#include <Arduino.h>
#include <SPI.h>
#include <avr/sleep.h>

#include "w2r_config.h"
#include "w2r_controller.h"

namespace {

class BenchBoard : public w2r::Board {
public:
    BenchBoard() : first_(false), addr_(0), read_(false) {
        for (uint8_t i = 0; i < sizeof regs_; ++i) regs_[i] = 0;
        regs_[w2r::Lsm6ds3::REG_WHO_AM_I] = w2r::cfg::IMU_WHO_AM_I;
    }
    uint32_t micros() override { return fake_us; }
    void irq_disable() override { noInterrupts(); }
    void irq_enable() override {
        // Sections are timed with interrupts off; keep them off.
        if (!timing) interrupts();
    }
    void imu_select() override {
        SPI.beginTransaction(SPISettings(w2r::cfg::IMU_SPI_HZ, MSBFIRST, SPI_MODE0));
        digitalWrite(10, LOW);  // the 328P's SS pin stands in for pin 30
        first_ = true;
    }
    void imu_deselect() override {
        digitalWrite(10, HIGH);
        SPI.endTransaction();
    }
    uint8_t spi_transfer(uint8_t out) override {
        // simavr takes ~100 us per SPI byte whatever the clock, so the bus
        // time is not simulated: bytes are counted and the script adds
        // 8 MHz SCK time (16 cycles + the wait loop's granularity) per byte.
        ++spi_bytes;
        if (first_) {
            first_ = false;
            read_ = out & 0x80;
            addr_ = out & 0x7F;
            return 0;
        }
        uint8_t a = addr_++;
        if (!read_) {
            regs_[a & 0x7F] = out;
            return 0;
        }
        return regs_[a & 0x7F];
    }
    void spi_read(uint8_t* buf, uint8_t n) override {
        // main.cpp's SPI.transfer(buf, n): its bus time is added per byte
        // like spi_transfer's; here only the register file is read.
        spi_bytes += n;
        for (uint8_t i = 0; i < n; ++i) buf[i] = regs_[(addr_++) & 0x7F];
        regs_[w2r::Lsm6ds3::REG_STATUS] = 0;  // the burst consumed the sample
    }
    void pin_write(uint8_t pin, bool high) override { digitalWrite(pin, high ? HIGH : LOW); }
    bool pin_read(uint8_t pin) override {
        // main.cpp's digitalRead(31) would run past the 328P's pin tables:
        // the same call on pin 2 (a plain input, no timer, like PC7 on the
        // megaAVR) stands in for its cost; the level is INT1 as the chip
        // drives it (data-ready routed in INT1_CTRL and an unread sample).
        bool level = digitalRead(2) == HIGH;
        if (pin != w2r::cfg::IMU_INT_PIN) return level;
        return (regs_[w2r::Lsm6ds3::REG_INT1_CTRL] & regs_[w2r::Lsm6ds3::REG_STATUS] & 0x03) != 0;
    }
    void pwm_write(uint8_t pin, uint8_t duty) override { analogWrite(pin, duty); }
    int serial_read() override { return -1; }
    int serial_room() override { return 63; }
    void serial_write(const uint8_t* data, uint8_t len) override {
        (void)data;
        sent += len;
    }
    void set_sample(int16_t ay, int16_t az, int16_t gx) {
        put16(w2r::Lsm6ds3::REG_OUTX_L_G, gx);
        put16(w2r::Lsm6ds3::REG_OUTX_L_G + 8, ay);
        put16(w2r::Lsm6ds3::REG_OUTX_L_G + 10, az);
        regs_[w2r::Lsm6ds3::REG_STATUS] = 0x03;  // XLDA | GDA: a fresh pair
    }

    uint32_t fake_us = 0;
    bool timing = false;
    uint32_t sent = 0;
    uint32_t spi_bytes = 0;

private:
    void put16(uint8_t r, int16_t v) {
        regs_[r] = (uint8_t)v;
        regs_[r + 1] = (uint8_t)((uint16_t)v >> 8);
    }
    uint8_t regs_[0x30];
    bool first_;
    uint8_t addr_;
    bool read_;
};

BenchBoard board;
w2r::Controller controller(board);

struct Stat {
    uint32_t n, sum, lo, hi;
    void add(uint32_t c) {
        if (n == 0 || c < lo) lo = c;
        if (c > hi) hi = c;
        sum += c;
        ++n;
    }
};

inline void t_start() {
    board.timing = true;
    noInterrupts();
    TIFR1 = _BV(TOV1);
    TCNT1 = 0;
}
inline uint32_t t_stop() {
    uint16_t t = TCNT1;
    uint32_t c = t;
    if (TIFR1 & _BV(TOV1)) c += 65536UL;
    board.timing = false;
    interrupts();
    return c;
}

void report(const char* name, const Stat& s) {
    Serial.print("W2R ");
    Serial.print(name);
    Serial.print(' ');
    Serial.print(s.n);
    Serial.print(' ');
    Serial.print(s.lo);
    Serial.print(' ');
    Serial.print(s.n ? s.sum / s.n : 0);
    Serial.print(' ');
    Serial.println(s.hi);
}

// Gray code along the forward direction, for simulated leg motion.
const bool GA[4] = {false, true, true, false};
const bool GB[4] = {false, false, true, true};
uint8_t gray[2] = {0, 0};
uint32_t poll_bytes = 0;

}  // namespace

void setup() {
    Serial.begin(115200);
    TCCR1A = 0;  // TIMER1: normal mode, clk/1 (its PWM pins are not used here)
    TCCR1B = _BV(CS10);
    // Empty-loop overhead of the timing itself.
    Stat zero = {0, 0, 0, 0};
    for (int i = 0; i < 10; ++i) {
        t_start();
        zero.add(t_stop());
    }
    uint32_t bias = zero.lo;

    controller.encoder_init(0, false, false);
    controller.encoder_init(1, false, false);
    controller.setup();
    uint8_t walk = w2r::gait::MODE_WALK;
    controller.handle_command(w2r::proto::MSG_SET_MODE, 1, &walk, 1);

    Stat outer = {0, 0, 0, 0}, inner = {0, 0, 0, 0}, telem = {0, 0, 0, 0}, poll = {0, 0, 0, 0},
         isr = {0, 0, 0, 0}, idle = {0, 0, 0, 0};
    w2r::Lsm6ds3 imu;
    imu.begin(board);
    for (int i = 0; i < 120; ++i) {
        // A body swinging through the guards' ranges, legs moving forward.
        int16_t ay = (int16_t)(-4000 + 70 * i);
        board.set_sample(ay, 7000, (int16_t)(i * 40 - 2400));
        board.fake_us += 1000;

        w2r::ImuRaw raw;
        uint32_t before = board.spi_bytes;
        t_start();
        imu.poll(board, raw);
        poll.add(t_stop() - bias);
        poll_bytes = board.spi_bytes - before;

        t_start();
        controller.outer_step(board.fake_us, raw);
        outer.add(t_stop() - bias);

        for (uint8_t leg = 0; leg < 2; ++leg) {
            gray[leg] = (uint8_t)((gray[leg] + 1) & 3);
            t_start();
            // What main.cpp's ISR does: read both channels, decode.
            bool a = digitalRead(w2r::cfg::LEGS[leg].enc_a_pin) == HIGH;
            bool b = digitalRead(w2r::cfg::LEGS[leg].enc_b_pin) == HIGH;
            (void)a;
            (void)b;
            controller.encoder_edge(leg, GA[gray[leg]], GB[gray[leg]]);
            isr.add(t_stop() - bias);
        }

        t_start();
        controller.inner_step(board.fake_us);
        inner.add(t_stop() - bias);

        controller.pump_tx();  // events go first; the ring is "empty" again
        t_start();
        controller.send_telemetry();
        telem.add(t_stop() - bias);
    }
    // The inner step's parts, for the record.
    Stat pid = {0, 0, 0, 0}, motor = {0, 0, 0, 0};
    w2r::Pid p0;
    p0.configure(w2r::cfg::PIDS[0], w2r::cfg::LEGS[0]);
    w2r::Motor m0;
    m0.attach(0);
    for (int i = 0; i < 50; ++i) {
        t_start();
        int16_t d = p0.update(600, 10 * i);
        pid.add(t_stop() - bias);
        t_start();
        m0.drive(board, (int16_t)(d - i));
        motor.add(t_stop() - bias);
    }
    report("pid_update", pid);
    report("motor_drive", motor);
    // One loop() pass with nothing due: no sample (INT1 low, so no bus
    // traffic), no inner tick or telemetry (the fake clock stands still),
    // nothing from the host. What every pass between the due work costs.
    // Two untimed passes first: they run the inner tick and the telemetry
    // frame that came due while the steps above were driven one by one.
    controller.loop();
    controller.loop();
    for (int i = 0; i < 20; ++i) {
        t_start();
        controller.loop();
        idle.add(t_stop() - bias);
    }

    report("outer_step", outer);
    report("imu_read", poll);
    report("inner_step", inner);
    report("telemetry", telem);
    report("encoder_edge", isr);
    report("loop_pass", idle);
    Serial.print("W2R rates ");
    Serial.print(w2r::cfg::INNER_HZ);
    Serial.print(' ');
    Serial.print(w2r::cfg::OUTER_HZ);
    Serial.print(' ');
    Serial.println(w2r::cfg::TELEMETRY_HZ);
    Serial.print("W2R spi_bytes_per_sample ");
    Serial.println(poll_bytes);
    Serial.print("W2R fault ");
    Serial.println(controller.fault());
    Serial.println("W2R end");
    Serial.flush();
    noInterrupts();
    sleep_enable();
    sleep_cpu();
}

void loop() {}
