// The virtual world behind the Arduino shim: clock, pins, interrupts, the
// serial link, SPI to the IMU model, the leg plants, and the C API that
// Python drives. Single instance per loaded library (the firmware's own
// state is global too), so Python loads a private copy per device.
#include <new>
#include <setjmp.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include <vector>

#include "Arduino.h"
#include "SPI.h"
#include "hil_api.h"
#include "leg_plant.h"
#include "lsm6ds3.h"
#include "util/atomic.h"

// The firmware under test (firmware/src/main.cpp or a test sketch).
void setup();
void loop();

HardwareSerial Serial;
SPIClass SPI;

namespace w2rhil {
namespace {

struct Pin {
    void (*isr)() = nullptr;
    int16_t mode = -1;       // -1: never configured (an input after reset)
    int16_t pwm = -1;        // analogWrite value, -1 when digital
    int16_t isr_mode = 0;
    bool out = false;        // output latch (digitalWrite)
    bool driven = false;     // a model drives this pin as an input
    bool in = false;         // level driven by the model
    bool pending = false;    // edge seen while interrupts were disabled
    uint8_t pad_[14];        // 32 bytes: pins[] indexes with a shift (hot path)
};
static_assert(sizeof(Pin) == 32, "Pin is 32 bytes");

// A byte FIFO used for the rings and the wire buffers.
class Fifo {
public:
    size_t size() const { return buf_.size() - head_; }
    bool empty() const { return size() == 0; }
    void push(uint8_t b) { buf_.push_back(b); }
    uint8_t front() const { return buf_[head_]; }
    uint8_t pop() {
        const uint8_t b = buf_[head_++];
        if (head_ == buf_.size()) { buf_.clear(); head_ = 0; }
        return b;
    }
    void clear() { buf_.clear(); head_ = 0; }
    size_t pop_into(uint8_t* out, size_t max) {
        const size_t n = size() < max ? size() : max;
        if (n) memcpy(out, buf_.data() + head_, n);
        head_ += n;
        if (head_ == buf_.size()) { buf_.clear(); head_ = 0; }
        return n;
    }

private:
    std::vector<uint8_t> buf_;
    size_t head_ = 0;
};

// Serial bits per byte (8N1) in units of baud x microseconds: a byte leaves
// when its credit, accumulated as elapsed_us x baud, reaches 10 x 1e6.
const uint64_t BYTE_CREDIT = 10ULL * 1000000ULL;

struct World {
    HilConfig cfg;
    bool inited = false;
    bool dead = false;
    char error[512] = {0};

    uint64_t now = 0;        // the firmware's clock
    uint64_t world = 0;      // plant integrated up to here (fixed steps)
    double dt_s = 0.0;       // step_us * 1e-6, the fixed world step in seconds
    Pin pins[HIL_PINS];
    bool irq = true;
    int isr_depth = 0;
    int pending = 0;         // pins with a pending flag (interrupts() is hot)
    uint64_t isr_calls = 0, isr_deferred = 0, loop_calls = 0;

    LegPlant legs[HIL_LEGS];
    // The driver inputs per leg as the pins show them, recomputed only
    // after a write to a driver pin (drv_mask): the world step runs 20k-40k
    // times per virtual second, pin writes ~1k.
    DriverInputs drv[HIL_LEGS];
    uint64_t drv_mask = 0;
    bool drv_dirty = true;
    Lsm6ds3 imu;
    Recording rec;
    bool cs_low = false;
    SPISettings spi;
    bool spi_ok = true;      // spi suits the LSM6DS3 (checked once per transaction)
    bool spi_in_txn = false;
    uint64_t spi_errors = 0;

    // Serial.
    bool begun = false;
    uint32_t baud = 0;
    Fifo tx_ring, tx_wire, rx_wire, rx_ring;
    uint64_t tx_credit = 0, rx_credit = 0, tx_t = 0, rx_t = 0;
    // The earliest W.now at which serial_update() can move a byte
    // (UINT64_MAX: idle link). Credit accrues linearly in time, so updating
    // only at these instants gives the same bytes at the same steps as
    // updating every step; anything that changes the rate or restarts a
    // byte (begin, a write to an empty ring, host bytes on an idle wire)
    // brings the link up to date first and reschedules.
    uint64_t link_due = UINT64_MAX;
    HilSerialStats ser;

    // Spin guard and escape from a firmware call that never returns.
    bool in_fw = false;
    uint32_t calls = 0;
    // Shim calls left before the spin guard looks (see shim_call): one
    // decrement on the hot path instead of a flag test, an increment and a
    // compare. Refilled on entry to the firmware.
    int64_t spin_budget = INT64_MAX;
    uint64_t call_start = 0, spin_us = 0;
    jmp_buf escape;
};

World W;

void fail(const char* fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(W.error, sizeof W.error, fmt, ap);
    va_end(ap);
    W.dead = true;
}

bool valid_pin(int p) { return p >= 0 && p < HIL_PINS; }

bool matches(int mode, bool old_level, bool level) {
    // LOW/HIGH (level interrupts) are approximated by their edges.
    switch (mode) {
    case CHANGE: return old_level != level;
    case RISING: case HIGH: return !old_level && level;
    case FALLING: case LOW: return old_level && !level;
    default: return false;
    }
}

void run_isr(Pin& p) {
    // An ISR runs with interrupts masked, as on the AVR.
    const bool was = W.irq;
    W.irq = false;
    ++W.isr_depth;
    ++W.isr_calls;
    p.isr();
    --W.isr_depth;
    W.irq = was;
}

void run_pending() {
    for (int i = 0; i < HIL_PINS && W.pending > 0; ++i) {
        Pin& p = W.pins[i];
        if (p.pending) {
            p.pending = false;  // one flag per pin: edges meanwhile merge
            --W.pending;
            if (p.isr) run_isr(p);
        }
    }
}

// A model changes the level on an input pin.
void drive_input(int pin, bool level) {
    Pin& p = W.pins[pin];
    const bool old = p.in;
    p.in = level;
    if (!p.isr || !matches(p.isr_mode, old, level)) return;
    if (W.irq && W.isr_depth == 0) {
        run_isr(p);
    } else {
        if (!p.pending) ++W.pending;
        p.pending = true;
        ++W.isr_deferred;
    }
}

bool driver_level(int pin) {
    // TB6612FNG inputs have pull-downs: an undriven pin reads low.
    const Pin& p = W.pins[pin];
    return p.mode == OUTPUT && p.out;
}

double pwm_duty(int pin) {
    const Pin& p = W.pins[pin];
    if (p.mode != OUTPUT) return 0.0;
    if (p.pwm < 0) return p.out ? 1.0 : 0.0;
    if (!((W.cfg.pwm_pins_mask >> pin) & 1)) return p.pwm >= 128 ? 1.0 : 0.0;
    return p.pwm / 255.0;
}

uint64_t byte_due(uint64_t t0, uint64_t credit, uint64_t baud) {
    // First time t >= t0 with credit + (t - t0) x baud >= BYTE_CREDIT.
    return baud ? t0 + (BYTE_CREDIT - credit + baud - 1) / baud : UINT64_MAX;
}

void link_schedule() {
    const uint64_t baud = W.baud ? W.baud : W.cfg.baud;
    uint64_t due = UINT64_MAX;
    if (!W.tx_ring.empty()) due = byte_due(W.tx_t, W.tx_credit, baud);
    if (!W.rx_wire.empty()) {
        const uint64_t r = byte_due(W.rx_t, W.rx_credit, baud);
        if (r < due) due = r;
    }
    W.link_due = due;
}

// Move the bytes whose last bit has gone by now (see World::link_due).
void serial_sync() {
    const uint64_t baud = W.baud ? W.baud : W.cfg.baud;
    if (!W.tx_ring.empty()) {
        W.tx_credit += (W.now - W.tx_t) * baud;
        while (W.tx_credit >= BYTE_CREDIT && !W.tx_ring.empty()) {
            W.tx_wire.push(W.tx_ring.pop());
            W.tx_credit -= BYTE_CREDIT;
            ++W.ser.tx_bytes;
        }
    }
    if (W.tx_ring.empty()) W.tx_credit = 0;  // idle line: the next byte starts afresh
    W.tx_t = W.now;
    if (!W.rx_wire.empty()) {
        W.rx_credit += (W.now - W.rx_t) * baud;
        while (W.rx_credit >= BYTE_CREDIT && !W.rx_wire.empty()) {
            const uint8_t b = W.rx_wire.pop();
            W.rx_credit -= BYTE_CREDIT;
            ++W.ser.rx_bytes;
            if (W.begun && W.rx_ring.size() < W.cfg.rx_ring) {
                W.rx_ring.push(b);
            } else {
                ++W.ser.rx_overruns;  // ring full, or the USART is not enabled
            }
        }
    }
    if (W.rx_wire.empty()) W.rx_credit = 0;
    W.rx_t = W.now;
    link_schedule();
}

inline void serial_update() {
    if (W.now >= W.link_due) serial_sync();
}

void imu_update() {
    W.imu.update(W.now);
    const int ip = W.cfg.imu_int_pin;
    const bool level = W.imu.int1();
    if (level != W.pins[ip].in) drive_input(ip, level);
}

// One fixed world step ending at time t: mechanics, encoder edges, IMU, link.
void world_step(uint64_t t) {
    W.now = t;
    const double dt = W.dt_s;  // world steps are whole steps: t - W.world == step_us
    W.world = t;
    const bool changed = W.drv_dirty;
    if (changed) {
        W.drv_dirty = false;
        const bool stby = driver_level(W.cfg.stby_pin);
        for (int i = 0; i < HIL_LEGS; ++i) {
            const HilLegConfig& c = W.legs[i].cfg;
            const DriverInputs in = {stby, driver_level(c.in1_pin), driver_level(c.in2_pin), pwm_duty(c.pwm_pin)};
            W.drv[i] = in;
        }
    }
    for (int i = 0; i < HIL_LEGS; ++i) {
        LegPlant& leg = W.legs[i];
        const HilLegConfig& c = leg.cfg;
        const bool was_moving = leg.moving();
        leg.step(W.drv[i], dt, changed);
        if (!was_moving && !leg.moving()) continue;  // held by stiction: no edges
        if (leg.stuck_at_us >= 0 && t >= static_cast<uint64_t>(leg.stuck_at_us)) continue;
        const int32_t target = leg.target_counts();
        while (leg.counts != target) {
            bool a0, b0, a1, b1;
            quadrature(leg.counts, &a0, &b0);
            leg.counts += leg.counts < target ? 1 : -1;
            ++leg.edges;
            quadrature(leg.counts, &a1, &b1);
            if (a0 != a1) drive_input(c.enc_a_pin, a1);
            if (b0 != b1) drive_input(c.enc_b_pin, b1);
        }
    }
    imu_update();
    serial_update();
}

// Move the clock to t; the plant catches up in whole steps.
void advance_to(uint64_t t) {
    const uint64_t step = W.cfg.step_us;
    while (W.world + step <= t) world_step(W.world + step);
    if (W.now == t) return;  // the last world step ended exactly here
    W.now = t;
    imu_update();
    serial_update();
}

// Every shim call a firmware makes: a firmware that spins waiting for time
// (or a pin) would hang a clock that only the harness moves, so after
// cfg.spin_calls calls inside one setup()/loop() each call costs 1 us, as a
// busy-wait on hardware burns time. A call running past max_loop_us is a
// hang: fail and leave the firmware through the escape.
void shim_spin();

inline void shim_call() {
    if (__builtin_expect(--W.spin_budget < 0, 0)) shim_spin();
}

__attribute__((noinline)) void shim_spin() {
    if (!W.in_fw) {  // an ISR between loop() calls: not the firmware's time
        W.spin_budget = INT64_MAX;
        return;
    }
    W.spin_budget = 0;  // every further call in this loop() comes here
    W.calls = W.cfg.spin_calls + 1;
    ++W.spin_us;
    advance_to(W.now + 1);
    if (W.now - W.call_start > W.cfg.max_loop_us) {
        fail("the firmware's %s did not return within %.3f s of virtual time (busy-waiting?)",
             W.loop_calls ? "loop()" : "setup()", W.cfg.max_loop_us / 1e6);
        W.in_fw = false;
        longjmp(W.escape, 1);
    }
}

#define W2R_ENTER_FIRMWARE()            \
    do {                                \
        W.in_fw = true;                 \
        W.calls = 0;                    \
        W.spin_budget = W.cfg.spin_calls; \
        W.call_start = W.now;           \
    } while (0)

}  // namespace
}  // namespace w2rhil

using namespace w2rhil;

// ---------------------------------------------------------------- Arduino API

void pinMode(uint8_t pin, uint8_t mode) {
    shim_call();
    if (!valid_pin(pin)) return;
    W.pins[pin].mode = mode;
    if ((W.drv_mask >> pin) & 1) W.drv_dirty = true;
}

void digitalWrite(uint8_t pin, uint8_t value) {
    shim_call();
    if (!valid_pin(pin)) return;
    Pin& p = W.pins[pin];
    p.out = value != LOW;
    p.pwm = -1;  // as on the AVR core: digitalWrite stops PWM on the pin
    if ((W.drv_mask >> pin) & 1) W.drv_dirty = true;
    if (pin == W.cfg.imu_cs_pin) {
        const bool low = p.mode == OUTPUT && !p.out;
        if (low && !W.cs_low) W.imu.select();
        if (!low && W.cs_low) W.imu.deselect();
        W.cs_low = low;
    }
}

int digitalRead(uint8_t pin) {
    shim_call();
    if (!valid_pin(pin)) return LOW;
    const Pin& p = W.pins[pin];
    if (p.driven) return p.in ? HIGH : LOW;
    if (p.mode == OUTPUT) return p.out ? HIGH : LOW;
    return p.mode == INPUT_PULLUP ? HIGH : LOW;
}

void analogWrite(uint8_t pin, int value) {
    shim_call();
    if (!valid_pin(pin)) return;
    Pin& p = W.pins[pin];
    p.mode = OUTPUT;  // the core's analogWrite makes the pin an output
    p.pwm = value < 0 ? 0 : value > 255 ? 255 : value;
    p.out = p.pwm >= 128;
    if ((W.drv_mask >> pin) & 1) W.drv_dirty = true;
}

unsigned long micros(void) {
    shim_call();
    return static_cast<uint32_t>(W.now);  // wraps at 2^32 like the AVR's
}

unsigned long millis(void) {
    shim_call();
    return static_cast<uint32_t>(W.now / 1000);
}

void delay(unsigned long ms) {
    shim_call();
    advance_to(W.now + static_cast<uint64_t>(ms) * 1000);
}

void delayMicroseconds(unsigned int us) {
    shim_call();
    advance_to(W.now + us);
}

void attachInterrupt(uint8_t interrupt, void (*isr)(void), int mode) {
    shim_call();
    if (!valid_pin(interrupt)) return;
    Pin& p = W.pins[interrupt];
    p.isr = isr;
    p.isr_mode = mode;
    if (p.pending) --W.pending;
    p.pending = false;
}

void detachInterrupt(uint8_t interrupt) {
    shim_call();
    if (!valid_pin(interrupt)) return;
    Pin& p = W.pins[interrupt];
    p.isr = nullptr;
    if (p.pending) --W.pending;
    p.pending = false;
}

void noInterrupts(void) { W.irq = false; }

void interrupts(void) {
    W.irq = true;
    if (W.pending && W.isr_depth == 0) run_pending();
}

int w2r_hil_irq_save(void) {
    const int was = W.irq ? 1 : 0;
    W.irq = false;
    return was;
}

void w2r_hil_irq_restore(int was) {
    if (was) interrupts();
}

// ---------------------------------------------------------------- Serial

void HardwareSerial::begin(unsigned long baud) {
    shim_call();
    serial_sync();  // bytes in flight so far went at the old rate
    W.begun = true;
    W.baud = static_cast<uint32_t>(baud);
    W.ser.baud = W.baud;
    link_schedule();
}

void HardwareSerial::end() {
    shim_call();
    serial_sync();  // bytes that arrived while enabled reach the ring
    W.begun = false;
}

int HardwareSerial::available() {
    shim_call();
    return static_cast<int>(W.rx_ring.size());
}

int HardwareSerial::read() {
    shim_call();
    return W.rx_ring.empty() ? -1 : W.rx_ring.pop();
}

int HardwareSerial::peek() {
    shim_call();
    return W.rx_ring.empty() ? -1 : W.rx_ring.front();
}

size_t HardwareSerial::write(uint8_t b) {
    shim_call();
    if (!W.begun) {
        ++W.ser.writes_before_begin;
        return 0;
    }
    if (W.tx_ring.size() >= W.cfg.tx_ring) {
        ++W.ser.tx_overflows;  // the real core would busy-wait here
        return 0;
    }
    if (W.tx_ring.empty()) {  // an idle line starts this byte now
        W.tx_t = W.now;
        W.tx_credit = 0;
        W.tx_ring.push(b);
        link_schedule();
    } else {
        W.tx_ring.push(b);
    }
    if (W.tx_ring.size() > W.ser.tx_ring_max) W.ser.tx_ring_max = static_cast<uint32_t>(W.tx_ring.size());
    return 1;
}

size_t HardwareSerial::write(const uint8_t* data, size_t n) {
    size_t done = 0;
    for (size_t i = 0; i < n; ++i) done += write(data[i]);
    return done;
}

int HardwareSerial::availableForWrite() {
    shim_call();
    return static_cast<int>(W.cfg.tx_ring - W.tx_ring.size());
}

void HardwareSerial::flush() {
    shim_call();
    // Waits (in virtual time, the world running) until the ring is empty.
    while (!W.tx_ring.empty() && !W.dead) advance_to(W.now + W.cfg.step_us);
}

size_t HardwareSerial::print(const char* s) { return write(reinterpret_cast<const uint8_t*>(s), strlen(s)); }

size_t HardwareSerial::print(long v) {
    char buf[24];
    snprintf(buf, sizeof buf, "%ld", v);
    return print(buf);
}

size_t HardwareSerial::println(const char* s) { return print(s) + print("\r\n"); }

size_t HardwareSerial::println(long v) { return print(v) + print("\r\n"); }

// ---------------------------------------------------------------- SPI

void SPIClass::begin() { shim_call(); }

void SPIClass::end() { shim_call(); }

void SPIClass::beginTransaction(SPISettings settings) {
    shim_call();
    W.spi = settings;
    W.spi_in_txn = true;
    // The LSM6DS3 speaks SPI mode 0 or 3, MSB first, up to 10 MHz.
    W.spi_ok = settings.bitOrder == MSBFIRST && settings.clock <= 10000000UL &&
               (settings.dataMode == SPI_MODE0 || settings.dataMode == SPI_MODE3);
}

void SPIClass::endTransaction() {
    shim_call();
    W.spi_in_txn = false;
}

uint8_t SPIClass::transfer(uint8_t data) {
    shim_call();
    if (!W.cs_low) return 0xFF;  // nobody selected: MISO floats high
    if (!W.spi_ok) {  // mode, bit order or clock wrong for the chip
        ++W.spi_errors;
        return 0xFF;
    }
    return W.imu.byte(data);
}

uint16_t SPIClass::transfer16(uint16_t data) {
    const uint8_t hi = transfer(static_cast<uint8_t>(data >> 8));
    const uint8_t lo = transfer(static_cast<uint8_t>(data & 0xFF));
    return static_cast<uint16_t>((hi << 8) | lo);
}

void SPIClass::transfer(void* buf, size_t count) {
    uint8_t* p = static_cast<uint8_t*>(buf);
    for (size_t i = 0; i < count; ++i) p[i] = transfer(p[i]);
}

// ---------------------------------------------------------------- C API

extern "C" {

int hil_init(const HilConfig* cfg) {
    W.~World();
    new (&W) World();
    if (!cfg || cfg->size != sizeof(HilConfig)) {
        fail("HilConfig size mismatch: caller %u, library %u (rebuild the HIL)",
             cfg ? cfg->size : 0u, static_cast<unsigned>(sizeof(HilConfig)));
        return -1;
    }
    W.cfg = *cfg;
    const HilConfig& c = W.cfg;
    if (c.step_us < 1 || c.step_us > 1000) {
        fail("step_us %u is outside 1..1000", c.step_us);
        return -1;
    }
    W.dt_s = static_cast<uint64_t>(c.step_us) * 1e-6;  // bit-identical to (t - world) * 1e-6
    int pins[] = {c.stby_pin, c.imu_cs_pin, c.imu_int_pin};
    for (int p : pins) {
        if (!valid_pin(p)) {
            fail("pin %d is outside 0..%d", p, HIL_PINS - 1);
            return -1;
        }
    }
    for (int i = 0; i < HIL_LEGS; ++i) {
        const HilLegConfig& l = c.legs[i];
        int lp[] = {l.in1_pin, l.in2_pin, l.pwm_pin, l.enc_a_pin, l.enc_b_pin};
        for (int p : lp) {
            if (!valid_pin(p)) {
                fail("leg %d: pin %d is outside 0..%d", i, p, HIL_PINS - 1);
                return -1;
            }
        }
        if (l.counts_per_rev <= 0 || l.no_load_dps <= 0 || l.rated_v <= 0 ||
            l.leg_inertia + l.rotor_inertia <= 0 || l.min_deg >= l.max_deg) {
            fail("leg %d: counts_per_rev, no_load_dps, rated_v, inertia must be positive and min_deg < max_deg", i);
            return -1;
        }
        W.legs[i].configure(l, c.battery_v);
        W.drv_mask |= (1ULL << l.in1_pin) | (1ULL << l.in2_pin) | (1ULL << l.pwm_pin);
        bool a, b;
        quadrature(W.legs[i].counts, &a, &b);
        W.pins[l.enc_a_pin].driven = W.pins[l.enc_b_pin].driven = true;
        W.pins[l.enc_a_pin].in = a;
        W.pins[l.enc_b_pin].in = b;
    }
    W.drv_mask |= 1ULL << c.stby_pin;
    W.drv_dirty = true;
    W.pins[c.imu_int_pin].driven = true;
    W.imu.configure(c.imu_who_am_i);
    W.imu.set_recording(&W.rec);
    W.inited = true;
    return 0;
}

int hil_set_recording(const double* t_s, const double* values6, uint64_t n) {
    if (n < 2) {
        fail("a recording needs at least two samples");
        return -1;
    }
    W.rec.set(t_s, values6, n, W.cfg.recording_loop != 0);
    return 0;
}

static int guarded(void (*fn)()) {
    if (!W.inited || W.dead) {
        if (!W.dead) fail("hil_init was not called");
        return -1;
    }
    if (setjmp(W.escape)) return -1;
    W2R_ENTER_FIRMWARE();
    fn();
    W.in_fw = false;
    return 0;
}

int hil_setup(void) { return guarded(setup); }

int hil_run_until(uint64_t t_us) {
    if (!W.inited || W.dead) {
        if (!W.dead) fail("hil_init was not called");
        return -1;
    }
    // One escape point for the whole run (setjmp per loop() would cost a
    // good share of a step).
    if (setjmp(W.escape)) return -1;
    const uint64_t step = W.cfg.step_us;
    while (W.now + step <= t_us) {
        if (W.now == W.world) {
            world_step(W.world + step);  // the usual case: exactly one world step
        } else {
            advance_to(W.now + step);  // a delay or the spin guard left the clock mid-step
        }
        W2R_ENTER_FIRMWARE();
        ++W.loop_calls;
        loop();
        W.in_fw = false;
    }
    return 0;
}

const char* hil_error(void) { return W.error; }

uint64_t hil_serial_write(const uint8_t* data, uint64_t n) {
    if (n == 0) return 0;
    const bool idle = W.rx_wire.empty();
    if (idle) {  // the first byte starts arriving now
        W.rx_t = W.now;
        W.rx_credit = 0;
    }
    for (uint64_t i = 0; i < n; ++i) W.rx_wire.push(data[i]);
    if (idle) link_schedule();
    return n;
}

uint64_t hil_serial_read(uint8_t* buf, uint64_t max) {
    return W.tx_wire.pop_into(buf, max < SIZE_MAX ? static_cast<size_t>(max) : SIZE_MAX);
}

uint64_t hil_serial_pending(void) { return W.tx_wire.size(); }

int64_t hil_run_read(uint64_t t_us, uint8_t* buf, uint64_t max) {
    if (hil_run_until(t_us) != 0) return -1;
    return static_cast<int64_t>(hil_serial_read(buf, max));
}

void hil_clock_state(HilClockState* out) {
    out->now_us = W.now;
    out->loop_calls = W.loop_calls;
    out->isr_calls = W.isr_calls;
    out->isr_deferred = W.isr_deferred;
    out->spin_us = W.spin_us;
    out->interrupts_enabled = W.irq ? 1 : 0;
    out->recording_ended = W.imu.recording_ended ? 1 : 0;
}

void hil_leg_state(int leg, HilLegState* out) {
    memset(out, 0, sizeof *out);
    if (leg < 0 || leg >= HIL_LEGS) return;
    const LegPlant& l = W.legs[leg];
    const double to_deg = 180.0 / 3.14159265358979323846;
    out->angle_deg = l.angle * to_deg;
    out->rate_dps = l.rate * to_deg;
    out->duty = l.duty;
    out->torque_nm = l.torque;
    out->counts = l.counts;
    out->edges = l.edges;
    out->drive = l.drive;
    out->min_seen_deg = l.min_seen * to_deg;
    out->max_seen_deg = l.max_seen * to_deg;
}

void hil_serial_stats(HilSerialStats* out) { *out = W.ser; }

void hil_imu_state(HilImuState* out) {
    memset(out, 0, sizeof *out);
    const Lsm6ds3& m = W.imu;
    out->ctrl1_xl = m.reg(REG_CTRL1_XL);
    out->ctrl2_g = m.reg(REG_CTRL2_G);
    out->ctrl3_c = m.reg(REG_CTRL3_C);
    out->int1_ctrl = m.reg(REG_INT1_CTRL);
    out->odr_xl_hz = m.odr_hz(false);
    out->odr_g_hz = m.odr_hz(true);
    out->accel_fs_g = m.accel_fs_g();
    out->gyro_fs_dps = m.gyro_fs_dps();
    out->xl_samples = m.xl_samples;
    out->g_samples = m.g_samples;
    out->xl_overwritten = m.xl_overwritten;
    out->g_overwritten = m.g_overwritten;
    out->spi_bytes = m.spi_bytes;
    out->spi_errors = W.spi_errors;
    out->who_am_i_reads = m.who_am_i_reads;
    out->int1_level = m.int1() ? 1 : 0;
    for (int i = 0; i < 6; ++i) {
        const uint8_t a = static_cast<uint8_t>(REG_OUTX_L_G + 2 * i);
        out->raw[i] = static_cast<int16_t>(m.reg(a) | (m.reg(static_cast<uint8_t>(a + 1)) << 8));
    }
}

int hil_pin_level(int pin) {
    if (!valid_pin(pin)) return -1;
    const Pin& p = W.pins[pin];
    if (p.driven) return p.in ? 1 : 0;
    if (p.mode == OUTPUT) return p.out ? 1 : 0;
    return p.mode == INPUT_PULLUP ? 1 : 0;
}

int hil_pin_mode(int pin) { return valid_pin(pin) ? W.pins[pin].mode : -1; }

int hil_pin_pwm(int pin) { return valid_pin(pin) ? W.pins[pin].pwm : -1; }

double hil_recording_end_s(void) { return W.rec.end_s(); }

void hil_fault_imu_absent(int absent_byte) { W.imu.set_absent(absent_byte < 0 ? -1 : (absent_byte & 0xFF)); }

void hil_fault_imu_freeze(int64_t t_us) { W.imu.set_freeze(t_us); }

void hil_fault_encoder_stuck(int leg, int64_t t_us) {
    if (leg >= 0 && leg < HIL_LEGS) W.legs[leg].stuck_at_us = t_us;
}

void hil_set_input(int pin, int level) {
    if (!valid_pin(pin)) return;
    W.pins[pin].driven = true;
    if ((level != 0) != W.pins[pin].in) drive_input(pin, level != 0);
}

}  // extern "C"
