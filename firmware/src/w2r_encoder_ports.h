// Encoder interrupts straight from the port registers (main.cpp and the
// cycle benchmark share this).
//
// Why not attachInterrupt: on the megaAVR core its port dispatcher loops over
// all 8 pins of the port, calls the handler through a pointer and clears the
// flags afterwards (about 210 cycles before the handler runs), and a handler
// with two digitalRead()s costs about 450 cycles an edge. At the motors' top
// speed with 4x decoding that is over a third of the CPU. Here one handler
// per port clears the port's flags, reads each encoder port's input register
// once (VPORTx.IN, one cycle) and feeds both legs' decoders; WInterrupts is
// never linked.
//
//   megaAVR (the robot, and the HIL, whose shim models these registers):
//     ports and bits from the board's pin map (cfg::ENC_*_PORT / _BIT);
//     setup() sets each line's PORTx.PINnCTRL input sense (both edges; A
//     rising only for 1x decoding; B not at all for 2x / 1x).
//   ATmega328P proxy (cycle benchmark only): the same handler on the
//     pin-change interrupts, ports from the classic Uno's pin numbering
//     (0-7 PORTD, 8-13 PORTB, 14-19 PORTC).
#ifndef W2R_ENCODER_PORTS_H
#define W2R_ENCODER_PORTS_H

#include <Arduino.h>
#include <avr/interrupt.h>

#include "w2r_config.h"
#ifdef ARDUINO_ARCH_MEGAAVR
#include "w2r_port_regs.h"
#endif

namespace w2r {
namespace encports {

#ifdef ARDUINO_ARCH_MEGAAVR
#define W2R_FOLD inline __attribute__((always_inline))
W2R_FOLD uint8_t a_port(uint8_t leg) { return cfg::ENC_A_PORT[leg]; }
W2R_FOLD uint8_t b_port(uint8_t leg) { return cfg::ENC_B_PORT[leg]; }
W2R_FOLD uint8_t a_bit(uint8_t leg) { return cfg::ENC_A_BIT[leg]; }
W2R_FOLD uint8_t b_bit(uint8_t leg) { return cfg::ENC_B_BIT[leg]; }
W2R_FOLD uint8_t a_mask(uint8_t leg) { return (uint8_t)(1u << cfg::ENC_A_BIT[leg]); }
W2R_FOLD uint8_t b_mask(uint8_t leg) { return (uint8_t)(1u << cfg::ENC_B_BIT[leg]); }

// Each used port's input register, read once.
struct Levels {
    uint8_t in[6];
    Levels() {
        if (W2R_ENC_PORTS & 0x01) in[0] = VPORTA.IN;
        if (W2R_ENC_PORTS & 0x02) in[1] = VPORTB.IN;
        if (W2R_ENC_PORTS & 0x04) in[2] = VPORTC.IN;
        if (W2R_ENC_PORTS & 0x08) in[3] = VPORTD.IN;
        if (W2R_ENC_PORTS & 0x10) in[4] = VPORTE.IN;
        if (W2R_ENC_PORTS & 0x20) in[5] = VPORTF.IN;
    }
};

inline void sense(uint8_t p, uint8_t bit, uint8_t isc) {
    volatile uint8_t& ctrl = (&ports::regs(p).PIN0CTRL)[bit];
    ctrl = (uint8_t)((ctrl & ~PORT_ISC_gm) | isc);
}

// Input sense per line, after pinMode (which keeps PINnCTRL's pull-up).
inline void enable() {
    for (uint8_t leg = 0; leg < cfg::LEG_COUNT; ++leg) {
        const uint8_t d = cfg::ENC_DECODING[leg];
        sense(cfg::ENC_A_PORT[leg], cfg::ENC_A_BIT[leg], d == 1 ? PORT_ISC_RISING_gc : PORT_ISC_BOTHEDGES_gc);
        if (d == 4) sense(cfg::ENC_B_PORT[leg], cfg::ENC_B_BIT[leg], PORT_ISC_BOTHEDGES_gc);
    }
}
#else
// Classic Uno numbering: port index 1 = B, 2 = C, 3 = D (as on the megaAVR's A..F scale).
#define W2R_FOLD inline __attribute__((always_inline))
W2R_FOLD uint8_t proxy_port(uint8_t pin) { return pin < 8 ? 3 : pin < 14 ? 1 : 2; }
W2R_FOLD uint8_t proxy_bit(uint8_t pin) { return pin < 8 ? pin : pin < 14 ? pin - 8 : pin - 14; }
W2R_FOLD uint8_t a_port(uint8_t leg) { return proxy_port(cfg::ENC_A_PIN[leg]); }
W2R_FOLD uint8_t b_port(uint8_t leg) { return proxy_port(cfg::ENC_B_PIN[leg]); }
W2R_FOLD uint8_t a_bit(uint8_t leg) { return proxy_bit(cfg::ENC_A_PIN[leg]); }
W2R_FOLD uint8_t b_bit(uint8_t leg) { return proxy_bit(cfg::ENC_B_PIN[leg]); }
W2R_FOLD uint8_t a_mask(uint8_t leg) { return (uint8_t)(1u << proxy_bit(cfg::ENC_A_PIN[leg])); }
W2R_FOLD uint8_t b_mask(uint8_t leg) { return (uint8_t)(1u << proxy_bit(cfg::ENC_B_PIN[leg])); }

// Whether a proxy port (1 = B, 2 = C, 3 = D) carries an encoder line:
// only those are read (each read is a volatile access the handler pays).
W2R_FOLD bool proxy_enc_port(uint8_t p) {
    return a_port(0) == p || b_port(0) == p || a_port(1) == p || b_port(1) == p;
}

struct Levels {
    uint8_t in[6];
    Levels() {
        if (proxy_enc_port(1)) in[1] = PINB;
        if (proxy_enc_port(2)) in[2] = PINC;
        if (proxy_enc_port(3)) in[3] = PIND;
    }
};

// The pin-change interrupts have one flag per port, not per pin: the lines
// that changed since the previous interrupt of that port stand for the flags.
inline uint8_t proxy_flags(uint8_t port, uint8_t now) {
    static uint8_t last[4];
    const uint8_t f = (uint8_t)(now ^ last[port]);
    last[port] = now;
    return f;
}

inline void enable() {
    for (uint8_t leg = 0; leg < cfg::LEG_COUNT; ++leg) {
        const uint8_t pins[2] = {cfg::ENC_A_PIN[leg], cfg::ENC_B_PIN[leg]};
        for (uint8_t ch = 0; ch < (cfg::ENC_DECODING[leg] == 4 ? 2 : 1); ++ch) {
            const uint8_t p = proxy_port(pins[ch]), bit = proxy_bit(pins[ch]);
            if (pins[ch] >= 20) continue;  // no such pin on the 328P
            if (p == 1) PCMSK0 |= (uint8_t)(1u << bit);
            if (p == 2) PCMSK1 |= (uint8_t)(1u << bit);
            if (p == 3) PCMSK2 |= (uint8_t)(1u << bit);
        }
    }
    PCIFR = _BV(PCIF0) | _BV(PCIF1) | _BV(PCIF2);
    PCICR = _BV(PCIE0) | _BV(PCIE1) | _BV(PCIE2);
}
#endif

// Both legs from one snapshot of the ports, after an interrupt of `port`
// whose flags were `flags` (the lines that fired). 4x: each leg's decoder
// follows the levels (a leg whose levels did not change returns at once).
// 2x / 1x: only channel A interrupts, so its flag says the edge happened
// (by the time the levels are read, a fast A may have moved on again).
// One leg per instantiation: its ports, bits and decoding are constants the
// compiler folds (an indexed table and a variable shift cost more than the
// decoding itself on an 8-bit AVR).
template <uint8_t LEG, class Controller>
inline __attribute__((always_inline)) void sample_leg(Controller& c, const Levels& v, uint8_t port, uint8_t flags) {
    const bool a = (v.in[a_port(LEG)] & a_mask(LEG)) != 0;
    const bool b = (v.in[b_port(LEG)] & b_mask(LEG)) != 0;
    if (cfg::ENC_DECODING[LEG] == 4) {
        c.encoder_edge(LEG, a, b);
    } else if (a_port(LEG) == port && (flags & a_mask(LEG))) {
        if (cfg::ENC_DECODING[LEG] == 2 && a_port(LEG) == b_port(LEG)) {
            // Both lines on one port: A != B is A's bit of the port byte
            // xor'ed with itself shifted by the distance to B's bit (no
            // level becomes a byte of its own; one register fewer to save).
            const uint8_t p = v.in[a_port(LEG)];
            const uint8_t x = a_bit(LEG) >= b_bit(LEG) ? (uint8_t)(p ^ (uint8_t)(p << (a_bit(LEG) - b_bit(LEG))))
                                                       : (uint8_t)(p ^ (uint8_t)(p >> (b_bit(LEG) - a_bit(LEG))));
            c.encoder_a_step(LEG, (x & a_mask(LEG)) != 0);
        } else {
            c.encoder_a_edge(LEG, a, b);
        }
    }
}

template <class Controller>
inline __attribute__((always_inline)) void sample(Controller& c, uint8_t port, uint8_t flags) {
    static_assert(cfg::LEG_COUNT == 2, "one sample_leg per leg");
    const Levels v;
    sample_leg<0>(c, v, port, flags);
    sample_leg<1>(c, v, port, flags);
}

template <class Controller>
inline void init(Controller& c) {
    const Levels v;
    for (uint8_t leg = 0; leg < cfg::LEG_COUNT; ++leg) {
        c.encoder_init(leg, (v.in[a_port(leg)] & a_mask(leg)) != 0, (v.in[b_port(leg)] & b_mask(leg)) != 0);
    }
}

}  // namespace encports
}  // namespace w2r

#if defined(ARDUINO_ARCH_MEGAAVR) && defined(__AVR__)
namespace w2r {
namespace encports {
// The ATmega4809's port handlers in assembly (not the HIL's shim of the
// chip, which runs the C++ above). avr-gcc 5.4 saves r0, r1 and SREG in
// every handler and the registers its decoding spreads over: 61 AVRxt
// cycles from the vector to RETI on this board (2x decoding, one leg's A
// on each port). Here, for a port whose one A line is a 1x / 2x leg's, the
// flags are cleared and tested, the sense taken from the levels as
// sample_leg takes it (2x: A != B; 1x: B low, A high by definition) and
// the leg's 16-bit count stepped, with SREG, r24 and r25 saved: ~47. Any
// other layout (a 4x leg, both A lines on one port) assembles the
// generic frame instead, which calls handle<PORT>(), the C++ handler, with
// every call-clobbered register saved. firmware/avr4809/cycles.py times
// both from the ELF; tests/test_firmware_4809_sim.py turns the legs.
W2R_FOLD constexpr uint8_t vport_in(uint8_t p) { return (uint8_t)(4 * p + 2); }        // VPORTx.IN
W2R_FOLD constexpr uint8_t vport_flags(uint8_t p) { return (uint8_t)(4 * p + 3); }     // VPORTx.INTFLAGS
W2R_FOLD bool fast_port(uint8_t p) {
    return cfg::ENC_DECODING[0] != 4 && cfg::ENC_DECODING[1] != 4 && (a_port(0) == p) != (a_port(1) == p);
}
W2R_FOLD uint8_t fast_leg(uint8_t p) { return a_port(0) == p ? 0 : 1; }
}  // namespace encports
}  // namespace w2r
static_assert(&VPORTB_IN == (volatile uint8_t*)4 + 2 && &VPORTE_INTFLAGS == (volatile uint8_t*)16 + 3,
              "VPORTx is 4 bytes from 0 (DIR, OUT, IN, INTFLAGS): iom4809.h");

#define W2R_ENC_PORT_ISR_ASM(vect, index, controller, handler)                                          \
    ISR(vect, ISR_NAKED) {                                                                               \
        __asm__ __volatile__(                                                                            \
            ".if %[fast]\n\t"                                                                            \
            "push r24\n\t"                                                                               \
            "in r24, __SREG__\n\t"                                                                       \
            "push r24\n\t"                                                                               \
            "push r25\n\t"                                                                               \
            "in r24, %[flags]\n\t"                                                                       \
            "out %[flags], r24\n\t"                                                                      \
            "sbrs r24, %[abit]\n\t"                                                                      \
            "rjmp 9f\n\t"                                                                                \
            "in r25, %[bin]\n\t"                                                                         \
            ".if %[dec] == 2\n\t"                                                                        \
            "in r24, %[ain]\n\t"                                                                         \
            "sbrc r24, %[abit]\n\t"                                                                      \
            ".endif\n\t"                                                                                 \
            "com r25\n\t" /* B's bit: B ^ A (2x), !B (1x): set = forward */                              \
            "sbrs r25, %[bbit]\n\t"                                                                      \
            "rjmp 1f\n\t"                                                                                \
            "lds r24, %[raw]\n\t"                                                                        \
            "lds r25, %[raw]+1\n\t"                                                                      \
            "adiw r24, 1\n\t"                                                                            \
            "rjmp 2f\n\t"                                                                                \
            "1:\n\t"                                                                                     \
            "lds r24, %[raw]\n\t"                                                                        \
            "lds r25, %[raw]+1\n\t"                                                                      \
            "sbiw r24, 1\n\t"                                                                            \
            "2:\n\t"                                                                                     \
            "sts %[raw], r24\n\t"                                                                        \
            "sts %[raw]+1, r25\n\t"                                                                      \
            "9:\n\t"                                                                                     \
            "pop r25\n\t"                                                                                \
            "pop r24\n\t"                                                                                \
            "out __SREG__, r24\n\t"                                                                      \
            "pop r24\n\t"                                                                                \
            "reti\n\t"                                                                                   \
            ".else\n\t"                                                                                  \
            "push r1\n\t"                                                                                \
            "push r0\n\t"                                                                                \
            "in r0, __SREG__\n\t"                                                                        \
            "push r0\n\t"                                                                                \
            "clr r1\n\t"                                                                                 \
            "push r18\n\tpush r19\n\tpush r20\n\tpush r21\n\tpush r22\n\tpush r23\n\t"                      \
            "push r24\n\tpush r25\n\tpush r26\n\tpush r27\n\tpush r30\n\tpush r31\n\t"                      \
            "call %x[fn]\n\t"                                                                            \
            "pop r31\n\tpop r30\n\tpop r27\n\tpop r26\n\tpop r25\n\tpop r24\n\t"                            \
            "pop r23\n\tpop r22\n\tpop r21\n\tpop r20\n\tpop r19\n\tpop r18\n\t"                            \
            "pop r0\n\t"                                                                                 \
            "out __SREG__, r0\n\t"                                                                       \
            "pop r0\n\t"                                                                                 \
            "pop r1\n\t"                                                                                 \
            "reti\n\t"                                                                                   \
            ".endif\n\t"                                                                                 \
            :                                                                                            \
            : [fast] "n"(w2r::encports::fast_port(index) ? 1 : 0),                                      \
              [flags] "I"(w2r::encports::vport_flags(index)),                                            \
              [abit] "n"(w2r::encports::a_bit(w2r::encports::fast_leg(index))),                          \
              [bbit] "n"(w2r::encports::b_bit(w2r::encports::fast_leg(index))),                          \
              [ain] "I"(w2r::encports::vport_in(index)),                                                 \
              [bin] "I"(w2r::encports::vport_in(w2r::encports::b_port(w2r::encports::fast_leg(index)))), \
              [dec] "n"(w2r::cfg::ENC_DECODING[w2r::encports::fast_leg(index)]),                         \
              [raw] "i"((controller).encoder_raw(w2r::encports::fast_leg(index))),                       \
              [fn] "i"(&handler));                                                                       \
    }
#endif

#undef W2R_FOLD

#endif
