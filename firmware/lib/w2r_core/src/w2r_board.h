// The only door from the portable core to the hardware. firmware/src/main.cpp
// implements it with the Arduino API; native tests and the cycle benchmark
// implement it with fakes. Keeping it this narrow is what lets the HIL build
// the unmodified firmware and lets every core module be tested on the host.
#ifndef W2R_BOARD_H
#define W2R_BOARD_H

#include <stdint.h>

namespace w2r {

class Board {
public:
    virtual uint32_t micros() = 0;

    // Interrupt masking for reading ISR-shared multi-byte data: an 8-bit MCU
    // reads an int32 in four instructions, and an encoder edge in between
    // would tear it. Only called from loop context (interrupts on).
    virtual void irq_disable() = 0;
    virtual void irq_enable() = 0;

    // IMU bus: select() starts a transaction with chip select asserted.
    virtual void imu_select() = 0;
    virtual void imu_deselect() = 0;
    virtual uint8_t spi_transfer(uint8_t out) = 0;
    // n bytes clocked in while sending zeros, inside a transaction. A board
    // with a block transfer overrides it: one virtual call per IMU sample
    // instead of twelve.
    virtual void spi_read(uint8_t* buf, uint8_t n) {
        for (uint8_t i = 0; i < n; ++i) buf[i] = spi_transfer(0);
    }

    // Any other device on the IMU's bus, by its chip-select pin (the NINA
    // WiFi module, pin 35 on the UNO WiFi Rev2): select() puts SPI0 in the
    // mode and clock that device needs and asserts its select, deselect()
    // releases it and restores the IMU's settings. Loop context only, as the
    // IMU's transactions are: the two never overlap. Default: a board with
    // no such device.
    virtual void spi_select(uint8_t cs_pin) { (void)cs_pin; }
    virtual void spi_deselect(uint8_t cs_pin) { (void)cs_pin; }
    // buf clocked out, what came back in its place (a command to the NINA:
    // one virtual call per transfer, not one per byte).
    virtual void spi_exchange(uint8_t* buf, uint8_t n) {
        for (uint8_t i = 0; i < n; ++i) buf[i] = spi_transfer(buf[i]);
    }

    // Digital pins (numbers from w2r::cfg): the motor driver's inputs, and
    // the IMU's data-ready line, read on every loop() pass, so a plain
    // digitalRead, nothing slower.
    virtual void pin_write(uint8_t pin, bool high) = 0;
    virtual bool pin_read(uint8_t pin) = 0;
    virtual void pwm_write(uint8_t pin, uint8_t duty) = 0;
    // A pin handed back to its device as an input (the NINA's GPIO0 after
    // its boot-mode strap). Default: a board with no such pin.
    virtual void pin_input(uint8_t pin) { (void)pin; }

    // Serial link. serial_room() is the free space in the transmit ring;
    // the core never writes more than that, so serial_write never waits.
    virtual int serial_read() = 0;  // -1 when nothing is pending
    virtual int serial_room() = 0;
    virtual void serial_write(const uint8_t* data, uint8_t len) = 0;

    // End of a loop() pass that left nothing queued: until micros() reaches
    // deadline_us the core has nothing to do unless an input it polls
    // changes (a pin level such as the IMU's data-ready line, or a received
    // byte). Edges on pins with an interrupt handler (the encoders) are
    // handled there and read back only at the inner tick. A board may sleep
    // until then; the HIL skips its virtual clock ahead
    // (hil/native/hil_clock.cpp). Default: nothing, loop() runs again.
    virtual void idle_until(uint32_t deadline_us) { (void)deadline_us; }
    // Independent motor cut-off: the controller kicks the watchdog once per
    // loop() pass; a pass that never ends lets it reset the MCU. Reset cause
    // as RSTCTRL.RSTFR flags (megaAVR: PORF 1, BORF 2, EXTRF 4, WDRF 8,
    // SWRF 16, UPDIRF 32), 0 when unknown. Defaults: a board without either.
    virtual void watchdog_kick() {}
    // Busy wait, start-up only (the IMU's boot and identification, with the
    // motors off); never from the control path. Default: spin on micros().
    virtual void wait_us(uint32_t us) {
        const uint32_t t0 = micros();
        while (micros() - t0 < us) {
        }
    }
    virtual uint8_t reset_cause() { return 0; }
    // Watchdog resets in a row up to this start (this one included; 0 after
    // a power-up, brown-out, reset pin or UPDI reset). Default: a board that
    // does not keep the count.
    virtual uint8_t watchdog_streak() { return 0; }
    // Brown-out detection as the chip runs it, in FUSE.BODCFG's layout
    // (level in bits 7:5, active mode in bits 3:2; identify's bod), read
    // back at start-up: the fuse is loaded into BOD.CTRLA/CTRLB at reset.
    // 0: off, or a board that cannot tell.
    virtual uint8_t bod_config() { return 0; }
    // EEPROM (the ATmega4809's NVMCTRL, w2r_store.h): read a byte; put a
    // byte into the page buffer (the page its address lies in); start the
    // erase-write of that page and return at once; busy while it runs.
    // Addresses 0-255 are the EEPROM, USERROW_AT.. the 64-byte USERROW
    // (written the same way, through the same page buffer: the WiFi
    // network, w2r_wifi.h). Defaults: a board without one (reads erased,
    // writes vanish).
    static const uint16_t USERROW_AT = 256;
    virtual uint8_t eeprom_read(uint16_t addr) {
        (void)addr;
        return 0xFF;
    }
    virtual void eeprom_buffer(uint16_t addr, uint8_t v) {
        (void)addr;
        (void)v;
    }
    virtual void eeprom_commit() {}
    virtual bool eeprom_busy() { return false; }

protected:
    // Boards are static objects never deleted through this interface; a
    // virtual destructor would drag operator delete into the AVR link.
    ~Board() {}
};

// Interrupts off for the scope of one atomic read. Always inline: -Os kept
// the constructor and destructor out of line, a call and a return around
// each virtual call, in the inner tick's read of the encoder counts. On the
// real target the board's irq_disable / irq_enable are the core's
// noInterrupts() / interrupts(), cli and sei: those two instructions here
// (one cycle each) instead of two virtual calls (~36 cycles a section on
// the 4809, twice an inner tick); the HIL and the proxy keep the calls.
class CriticalSection {
public:
#if defined(__AVR__) && !defined(__AVR_ATmega328P__)
    __attribute__((always_inline)) explicit CriticalSection(Board& b) : b_(b) {
        __asm__ __volatile__("cli" ::: "memory");
    }
    __attribute__((always_inline)) ~CriticalSection() { __asm__ __volatile__("sei" ::: "memory"); }
#else
    __attribute__((always_inline)) explicit CriticalSection(Board& b) : b_(b) { b_.irq_disable(); }
    __attribute__((always_inline)) ~CriticalSection() { b_.irq_enable(); }
#endif

private:
    CriticalSection(const CriticalSection&);
    CriticalSection& operator=(const CriticalSection&);
    Board& b_;
};

}  // namespace w2r

#endif
