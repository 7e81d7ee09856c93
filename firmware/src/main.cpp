// walk2roll firmware: board wiring only. Everything the robot does lives in
// the portable core (firmware/lib/w2r_core); this file maps w2r::Board onto
// the Arduino API and owns the interrupt handlers (encoder ports, the
// serial link's USART).
//
// The same file builds for the robot (UNO WiFi Rev2, megaAVR core), for the
// HIL (its Arduino shim) and for the ATmega328P proxy build (firmware/avr).
// On the proxy the IMU pins (30, 31) and the encoder pins' interrupts do not
// exist: that build checks that the firmware compiles, links and fits, and
// feeds the cycle benchmark; it is not a robot. In particular pin_read(31),
// the IMU's data-ready line (PC7 on the UNO WiFi Rev2), compiles there to a
// digitalRead past the classic core's pin tables: meaningless on a 328P, and
// never run (the benchmark has its own board).
#include <Arduino.h>
#include <SPI.h>
#include <avr/wdt.h>
#include <string.h>

#include "w2r_config.h"
#include "w2r_controller.h"
#include "w2r_encoder_ports.h"
#ifdef ARDUINO_ARCH_MEGAAVR
#include "w2r_clock.h"
#include "w2r_port_regs.h"
#endif
#include "w2r_pwm.h"
#include "w2r_usart.h"
#ifdef ARDUINO_ARCH_MEGAAVR
#include "w2r_wifi.h"
#endif

// Defined by the HIL only (hil/native/hil_clock.cpp: the virtual clock skips
// the loop() passes that would find nothing to do); on the robot it stays
// undefined, its address is null and idle_until() does nothing.
extern "C" void w2r_idle_until(uint32_t deadline_us) __attribute__((weak));

namespace {

#ifdef ARDUINO_ARCH_MEGAAVR
// SPI settings on the megaAVR core. SPI.begin() and SPI.beginTransaction()
// take the ArduinoCore-API SPISettings and convert it with the core's
// SPISettingsMegaAVR(SPISettings&), which constructs a temporary in its body
// and throws it away (ArduinoCore-megaavr issue 106, open in 1.8.8): SPI0's
// CTRLA / CTRLB get whatever bytes were on the stack, so the IMU may read as
// absent or SPI.transfer() may wait for ever with the motors on. So the IMU's
// settings go into the registers once, after SPI.begin(), and no transaction
// API is used: the IMU is the only device the firmware puts on this bus.
// 16 MHz / (PRESC 4 or 16), doubled by CLK2X: the four rates the spec allows.
static_assert(F_CPU == 16000000UL, "SPI0 prescaler values assume the 16 MHz clock");
const uint8_t IMU_SPI_CTRLA =
    SPI_MASTER_bm | SPI_ENABLE_bm |
    (w2r::cfg::IMU_SPI_HZ >= 8000000UL   ? (SPI_PRESC_DIV4_gc | SPI_CLK2X_bm)
     : w2r::cfg::IMU_SPI_HZ >= 4000000UL ? SPI_PRESC_DIV4_gc
     : w2r::cfg::IMU_SPI_HZ >= 2000000UL ? (SPI_PRESC_DIV16_gc | SPI_CLK2X_bm)
                                         : SPI_PRESC_DIV16_gc);  // MSB first (DORD = 0)
const uint8_t IMU_SPI_CTRLB = SPI_SSD_bm | SPI_MODE_0_gc;        // no SS pin as master, mode 0, unbuffered

void imu_spi_setup() {
    SPI0.CTRLA = IMU_SPI_CTRLA;
    SPI0.CTRLB = IMU_SPI_CTRLB;
}

// Watchdog: ~64 ms (64 cycles of the 1.024 kHz ULP oscillator). One loop()
// pass takes about a millisecond and setup() a few; only a pass that never
// ends (a bus that never completes, a corrupted stack) lets it expire. The
// reset releases every pin and the TB6612FNG's pull-downs put it in standby.
void watchdog_start() { _PROTECTED_WRITE(WDT.CTRLA, WDT_PERIOD_64CLK_gc); }

// RSTCTRL.RSTFR names the cause of this reset; clear it (write 1s) so the
// next reset reports only its own.
uint8_t take_reset_cause() {
    uint8_t f = RSTCTRL.RSTFR;
    RSTCTRL.RSTFR = f;
    return f;
}

// The BOD runs with what the reset loaded from FUSE.BODCFG: its level into
// CTRLB, its modes (sleep, active, sampling rate) into CTRLA's low bits,
// which lie where the fuse has them. Put back together in the fuse's layout.
uint8_t read_bod() {
    return (uint8_t)(((BOD.CTRLB & BOD_LVL_gm) << FUSE_LVL_gp) |
                     (BOD.CTRLA & (BOD_SAMPFREQ_bm | BOD_ACTIVE_gm | BOD_SLEEP_gm)));
}
#else
// The ATmega328P proxy (firmware/avr): the classic core's SPISettings works.
void imu_spi_setup() {}
void watchdog_start() { wdt_enable(WDTO_60MS); }
// MCUSR bits mapped onto RSTFR's (PORF 1, BORF 2, EXTRF 4, WDRF 8).
uint8_t take_reset_cause() {
    uint8_t m = MCUSR;
    MCUSR = 0;
    return (uint8_t)((m & _BV(PORF) ? 0x01 : 0) | (m & _BV(BORF) ? 0x02 : 0) | (m & _BV(EXTRF) ? 0x04 : 0) |
                     (m & _BV(WDRF) ? 0x08 : 0));
}
// Its BOD fuse is not readable as a register: reported as off.
uint8_t read_bod() { return 0; }
#endif

// Watchdog resets in a row, kept across them in RAM the start-up code does
// not clear; any other reset starts it again, so its power-up garbage is
// never read as a count.
uint8_t watchdog_streak_ __attribute__((section(".noinit")));

// RSTFR's WDRF (8) without PORF, BORF, EXTRF or UPDIRF (1, 2, 4, 32).
uint8_t count_watchdog_resets(uint8_t cause) {
    if ((cause & 0x08) == 0 || (cause & 0x27) != 0) return watchdog_streak_ = 0;
    if (watchdog_streak_ < 255) ++watchdog_streak_;
    return watchdog_streak_;
}

#if defined(ARDUINO_ARCH_MEGAAVR) && !defined(W2R_NO_FIELD)
// The EEPROM lies in the data space at MAPPED_EEPROM_START (0x1400): a load
// reads it, a store fills the NVMCTRL page buffer for the page of that
// address; the erase-write command (CCP-protected) then writes the page,
// EEBUSY set meanwhile. (The HIL's avr/io.h models the same three.)
#ifndef W2R_EEPROM_BYTE
#define W2R_EEPROM_BYTE(a) (*(volatile uint8_t*)(MAPPED_EEPROM_START + (a)))
#endif
// The USERROW (64 bytes at USER_SIGNATURES_START, 0x1300) the same way: the
// WiFi network stored over USB (w2r_wifi.h).
#ifndef W2R_USERROW_BYTE
#define W2R_USERROW_BYTE(a) (*(volatile uint8_t*)(USER_SIGNATURES_START + (a)))
#endif
static_assert(MAPPED_EEPROM_SIZE == w2r::proto::EEPROM_BYTES && MAPPED_EEPROM_PAGE_SIZE == w2r::proto::EEPROM_PAGE_BYTES,
              "codegen/protocol.py's EEPROM figures are the ATmega4809's");
#endif

class ArduinoBoard : public w2r::Board {
public:
#ifdef W2R_CLOCK_FROM_TCB3
    // The core's micros() value from its own TCB3 state, in half the cycles
    // (w2r_clock.h says why it is the same clock).
    uint32_t micros() override { return w2r_clock_us(); }
#else
    uint32_t micros() override { return ::micros(); }
#endif
    void irq_disable() override { noInterrupts(); }
    void irq_enable() override { interrupts(); }
#ifdef ARDUINO_ARCH_MEGAAVR
    // The IMU's chip select is pin 30 = PB3 (variants/uno2018/pins_arduino.h):
    // one OUTCLR / OUTSET store (atomic, no read-modify-write) instead of
    // digitalWrite's table lookups, twice per bus transaction. PORTB through
    // w2r_port_regs.h: the board's UNO_WIFI_REV2_328MODE replaces the PORTB macro.
    static_assert(w2r::cfg::IMU_CS_PIN == 30, "the UNO WiFi Rev2's IMU chip select is pin 30, PB3");
    void imu_select() override { w2r::ports::regs(w2r::ports::B).OUTCLR = PIN3_bm; }
    void imu_deselect() override { w2r::ports::regs(w2r::ports::B).OUTSET = PIN3_bm; }
    // The NINA-W102 (chip select pin 35 = PF2): SPI mode 0 at 8 MHz as
    // WiFiNINA runs it, set in the registers (not SPISettings, core issue
    // 106); the IMU's settings come back on deselect.
    static_assert(w2r::nina::CS_PIN == 35, "the UNO WiFi Rev2's NINA chip select is pin 35, PF2");
    void spi_select(uint8_t) override {
        SPI0.CTRLA = SPI_MASTER_bm | SPI_ENABLE_bm | SPI_PRESC_DIV4_gc | SPI_CLK2X_bm;
        SPI0.CTRLB = SPI_SSD_bm | SPI_MODE_0_gc;
        w2r::ports::regs(w2r::ports::F).OUTCLR = PIN2_bm;
    }
    void spi_deselect(uint8_t) override {
        w2r::ports::regs(w2r::ports::F).OUTSET = PIN2_bm;
        imu_spi_setup();
    }
#else
    void imu_select() override {
        SPI.beginTransaction(SPISettings(w2r::cfg::IMU_SPI_HZ, MSBFIRST, SPI_MODE0));
        digitalWrite(w2r::cfg::IMU_CS_PIN, LOW);
    }
    void imu_deselect() override {
        digitalWrite(w2r::cfg::IMU_CS_PIN, HIGH);
        SPI.endTransaction();
    }
#endif
#ifdef ARDUINO_ARCH_MEGAAVR
    // SPI0 straight from its registers, inline: the core's SPI.transfer
    // (SPI.cpp) costs a call, a nop and a return around every byte, and
    // the buffer form a call per byte more, about half again the 16 cycles
    // a byte takes on the bus at 8 MHz (the fastest SPI0 clocks, F_CPU / 2,
    // and the rate WiFiNINA drives the NINA at: SPISettings(8000000, ...)
    // in spi_drv.cpp). Unbuffered mode (CTRLB.BUFEN 0, both devices'
    // settings): DATA written sends a byte, IF rises when its reply is in,
    // and reading DATA after INTFLAGS clears IF. The HIL shim models these
    // three (hil/native/avr/io.h).
    static inline __attribute__((always_inline)) uint8_t spi0_byte(uint8_t out) {
        SPI0.DATA = out;
        while (!(SPI0.INTFLAGS & SPI_IF_bm)) {
        }
        return SPI0.DATA;
    }
    uint8_t spi_transfer(uint8_t out) override { return spi0_byte(out); }
    void spi_read(uint8_t* buf, uint8_t n) override {
        for (uint8_t* end = buf + n; buf != end; ++buf) *buf = spi0_byte(0);
    }
    // The NINA's commands (up to 73 bytes a transfer): the next byte is
    // loaded and the pointer stepped while the bus shifts the current one,
    // so only DATA's read (it clears IF) and the next write stand between
    // two bytes: the register accesses of spi0_byte, in its order (the
    // 4809 simulation: a 73-byte INSERT_DATABUF 3217 -> 2251 cycles).
    void spi_exchange(uint8_t* buf, uint8_t n) override {
        if (n == 0) return;
        SPI0.DATA = *buf;
        for (uint8_t* last = buf + n - 1; buf != last; ++buf) {
            const uint8_t next = buf[1];
            while (!(SPI0.INTFLAGS & SPI_IF_bm)) {
            }
            *buf = SPI0.DATA;
            SPI0.DATA = next;
        }
        while (!(SPI0.INTFLAGS & SPI_IF_bm)) {
        }
        *buf = SPI0.DATA;
    }
#else
    uint8_t spi_transfer(uint8_t out) override { return SPI.transfer(out); }
    void spi_read(uint8_t* buf, uint8_t n) override {
        memset(buf, 0, n);
        SPI.transfer(buf, n);
    }
    void spi_exchange(uint8_t* buf, uint8_t n) override { SPI.transfer(buf, n); }
#endif
#ifdef ARDUINO_ARCH_MEGAAVR
    // The motor driver's direction and standby pins (up to the tick rate)
    // and the NINA's: one OUTSET / OUTCLR store on the pin's port (the
    // board pin map, w2r_config.h). What digitalWrite does besides (about
    // 70 cycles) is void here: every pin written so is an output from
    // setup() on (its DIR test), and none is a PWM pin's, whose timer
    // channel it would switch off (turnOffPWM): codegen refuses a pin used
    // twice, and only w2r_pwm.h enables a channel, on the legs' PWM pins.
    void pin_write(uint8_t pin, bool high) override {
        if (pin >= w2r::cfg::BOARD_PINS) return;
        PORT_t& p = w2r::ports::regs(w2r::cfg::PIN_PORT[pin]);
        if (high) {
            p.OUTSET = w2r::cfg::PIN_MASK[pin];
        } else {
            p.OUTCLR = w2r::cfg::PIN_MASK[pin];
        }
    }
#else
    void pin_write(uint8_t pin, bool high) override { digitalWrite(pin, high ? HIGH : LOW); }
#endif
#ifdef ARDUINO_ARCH_MEGAAVR
    // IMU_INT_PIN: the LSM6DS3's INT1 (data-ready), polled every loop() pass:
    // pin 31 = PC7 (variants/uno2018/pins_arduino.h), one VPORTC.IN load
    // instead of digitalRead's table lookups.
    static_assert(w2r::cfg::IMU_INT_PIN == 31, "the UNO WiFi Rev2's IMU data-ready line is pin 31, PC7");
    static_assert(w2r::cfg::PIN_PORT[w2r::nina::GPIO0_PIN] == w2r::ports::A &&
                      w2r::cfg::PIN_MASK[w2r::nina::GPIO0_PIN] == PIN6_bm,
                  "the UNO WiFi Rev2's NINA GPIO0 is pin 28, PA6");
    bool pin_read(uint8_t pin) override {
        if (pin == w2r::cfg::IMU_INT_PIN) return (VPORTC.IN & PIN7_bm) != 0;
        if (pin == w2r::nina::ACK_PIN) return (VPORTF.IN & PIN3_bm) != 0;  // PF3
        // The NINA's "data waiting", read by every idle pass of the link
        // (w2r_wifi.cpp next_action): digitalRead's lookups and its
        // turnOffPWM were ~150 cycles of each (the 4809 simulation).
        if (pin == w2r::nina::GPIO0_PIN) return (VPORTA.IN & PIN6_bm) != 0;  // PA6
        return digitalRead(pin) == HIGH;
    }
#else
    bool pin_read(uint8_t pin) override { return digitalRead(pin) == HIGH; }
#endif
    void pwm_write(uint8_t pin, uint8_t duty) override { w2r::pwm::write(pin, duty); }
    void pin_input(uint8_t pin) override { pinMode(pin, INPUT); }
    // The project's USART driver (w2r_usart.h), not the core's Serial.
    int serial_read() override { return w2r::usart::read(); }
    int serial_room() override { return w2r::usart::room(); }
    void serial_write(const uint8_t* data, uint8_t len) override {
        w2r::usart::write(data, len);
#ifdef ARDUINO_ARCH_MEGAAVR
        wifi.tee(data, len);  // the same frames over WiFi
#endif
    }
    void idle_until(uint32_t deadline_us) override {
        if (w2r_idle_until) w2r_idle_until(deadline_us);
    }
    void watchdog_kick() override { wdt_reset(); }
    void wait_us(uint32_t us) override {
        delay(us / 1000UL);
        delayMicroseconds((unsigned int)(us % 1000UL));
    }
    uint8_t reset_cause() override { return reset_cause_; }
    uint8_t watchdog_streak() override { return streak_; }
    uint8_t bod_config() override { return bod_; }
#if defined(ARDUINO_ARCH_MEGAAVR) && !defined(W2R_NO_FIELD)
    uint8_t eeprom_read(uint16_t addr) override {
        return addr < USERROW_AT ? W2R_EEPROM_BYTE(addr) : W2R_USERROW_BYTE(addr - USERROW_AT);
    }
    void eeprom_buffer(uint16_t addr, uint8_t v) override {
        if (addr < USERROW_AT) {
            W2R_EEPROM_BYTE(addr) = v;
        } else {
            W2R_USERROW_BYTE(addr - USERROW_AT) = v;
        }
    }
    void eeprom_commit() override { _PROTECTED_WRITE_SPM(NVMCTRL.CTRLA, NVMCTRL_CMD_PAGEERASEWRITE_gc); }
    bool eeprom_busy() override { return (NVMCTRL.STATUS & NVMCTRL_EEBUSY_bm) != 0; }
#endif

    uint8_t reset_cause_ = 0;
    uint8_t streak_ = 0;
    uint8_t bod_ = 0;
#ifdef ARDUINO_ARCH_MEGAAVR
    w2r::Wifi wifi;
#endif
};

ArduinoBoard board;
w2r::Controller controller(board);

}  // namespace

void setup() {
    using namespace w2r::cfg;
    board.reset_cause_ = take_reset_cause();
    board.streak_ = count_watchdog_resets(board.reset_cause_);
    board.bod_ = read_bod();
    watchdog_start();
    // Power-up state for the controller: after a reset the chip re-runs static
    // initialisation anyway (this repeats it); the HIL's watchdog model
    // re-enters setup() in the same process, where it does not.
    new (&controller) w2r::Controller(board);
    pinMode(STBY_PIN, OUTPUT);
    digitalWrite(STBY_PIN, LOW);  // driver off until the controller says otherwise
    for (uint8_t i = 0; i < LEG_COUNT; ++i) {
        const LegCfg& L = LEGS[i];
        pinMode(L.in1_pin, OUTPUT);
        pinMode(L.in2_pin, OUTPUT);
        pinMode(L.pwm_pin, OUTPUT);
        pinMode(L.enc_a_pin, INPUT_PULLUP);
        pinMode(L.enc_b_pin, INPUT_PULLUP);
    }
    pinMode(IMU_CS_PIN, OUTPUT);
    digitalWrite(IMU_CS_PIN, HIGH);
    pinMode(IMU_INT_PIN, INPUT);
    SPI.begin();
    imu_spi_setup();
    w2r::usart::begin(BAUD);

    w2r::encports::init(controller);
    w2r::encports::enable();  // the port handlers below, not attachInterrupt
#ifdef ARDUINO_ARCH_MEGAAVR
    // The NINA-W102 (w2r_wifi.h): its select high (the variant does so too),
    // ready line in, reset and GPIO0 driven by the link's start-up. Before
    // the controller's start-up: its identify frame is the link's announce.
    new (&board.wifi) w2r::Wifi();
    controller.set_wifi_config(&board.wifi);
    pinMode(w2r::nina::CS_PIN, OUTPUT);
    digitalWrite(w2r::nina::CS_PIN, HIGH);
    pinMode(w2r::nina::ACK_PIN, INPUT);
    pinMode(w2r::nina::RESETN_PIN, OUTPUT);
    pinMode(w2r::nina::GPIO0_PIN, OUTPUT);
    // The IMU's bus is the NINA's too: after the watchdog resets that make
    // the controller leave the IMU alone, WiFi keeps off the bus as well
    // (its transfers hung the same way: reset after reset).
    if (board.streak_ < w2r::Controller::WATCHDOG_GIVE_UP) board.wifi.begin(board);
#endif
    controller.setup();
}

// The WiFi link after the controller, one SPI transfer at most per pass:
// the two devices on SPI0 take turns and never overlap.
void loop() {
    controller.loop();
#ifdef ARDUINO_ARCH_MEGAAVR
    if (board.streak_ >= w2r::Controller::WATCHDOG_GIVE_UP) return;
    board.wifi.poll(board, controller.eeprom_idle());
    // A command that came over WiFi with the right tag: handled as one
    // from serial (its answer goes out on both links).
    uint8_t type, seq, len;
    const uint8_t* payload;
    if (board.wifi.command(type, seq, payload, len)) controller.handle_wifi_command(type, seq, payload, len);
    if (board.wifi.identify_wanted()) controller.send_identify();
    uint8_t w[w2r::proto::WIFI_SIZE];
    if (board.wifi.report(w) && controller.send_frame(w2r::proto::MSG_WIFI, w, sizeof w)) {
        board.wifi.reported();
        controller.wifi_link(board.wifi.state(), board.wifi.state() == w2r::Wifi::UP ? board.wifi.rssi() : 0);
    }
#endif
}

W2R_USART_ISRS

// Encoder edges (w2r_encoder_ports.h): one handler per port carrying an
// encoder line; it clears the flags it saw (write 1s) and samples both legs.
#if defined(ARDUINO_ARCH_MEGAAVR) && defined(__AVR__)
// The real chip: the handler in assembly where the layout allows, else a
// frame around the C++ one (w2r_encoder_ports.h).
#define W2R_PORT_ISR(vect, vport, index)                                \
    __attribute__((noinline, used)) void port_handler_##index() {       \
        uint8_t f = vport.INTFLAGS;                                     \
        vport.INTFLAGS = f;                                             \
        w2r::encports::sample(controller, index, f);                    \
    }                                                                   \
    W2R_ENC_PORT_ISR_ASM(vect, index, controller, port_handler_##index)
#elif defined(ARDUINO_ARCH_MEGAAVR)
#define W2R_PORT_ISR(vect, vport, index)              \
    ISR(vect) {                                       \
        uint8_t f = vport.INTFLAGS;                   \
        vport.INTFLAGS = f;                           \
        w2r::encports::sample(controller, index, f);  \
    }
#endif
#ifdef ARDUINO_ARCH_MEGAAVR
#if W2R_ENC_PORTS & 0x01
W2R_PORT_ISR(PORTA_PORT_vect, VPORTA, 0)
#endif
#if W2R_ENC_PORTS & 0x02
W2R_PORT_ISR(PORTB_PORT_vect, VPORTB, 1)
#endif
#if W2R_ENC_PORTS & 0x04
W2R_PORT_ISR(PORTC_PORT_vect, VPORTC, 2)
#endif
#if W2R_ENC_PORTS & 0x08
W2R_PORT_ISR(PORTD_PORT_vect, VPORTD, 3)
#endif
#if W2R_ENC_PORTS & 0x10
W2R_PORT_ISR(PORTE_PORT_vect, VPORTE, 4)
#endif
#if W2R_ENC_PORTS & 0x20
W2R_PORT_ISR(PORTF_PORT_vect, VPORTF, 5)
#endif
#else
// ATmega328P proxy: the pin-change interrupts (their flags clear on entry).
ISR(PCINT0_vect) { w2r::encports::sample(controller, 1, w2r::encports::proxy_flags(1, PINB)); }
ISR(PCINT1_vect) { w2r::encports::sample(controller, 2, w2r::encports::proxy_flags(2, PINC)); }
ISR(PCINT2_vect) { w2r::encports::sample(controller, 3, w2r::encports::proxy_flags(3, PIND)); }
#endif
