// Quadrature decoding, 4x, 2x or 1x (legs.*.encoder_decoding). edge() runs
// in the encoder pin-change ISRs with both channel levels; count() is read from loop context under a critical
// section, because a 32-bit read on an 8-bit MCU is four loads an edge can
// split (the original sketch's torn-read race).
//
// Sign: channel A leading channel B counts up, i.e. (A,B) stepping
// 00 -> 10 -> 11 -> 01 -> 00 is +1 per edge. An illegal transition (both
// channels changed between two ISR runs: a missed edge) is counted in
// errors() and does not move the count, since its direction is unknowable.
//
// 2x and 1x: only channel A interrupts (both edges, or rising only); B is
// read with it and gives the direction (forward: A rises with B low, falls
// with B high). Half or a quarter of the interrupts, and of the resolution.
//
// The interrupt counts in 16 bits (two loads and two stores an edge instead
// of four each, and two registers fewer to save: ~20 of the handler's ~115
// cycles on the AVR); loop context extends it to the 32-bit count. That is
// exact while fewer than 32768 edges pass between two folds:
// the inner tick folds (fold) every millisecond, and a leg makes ~7 edges a
// millisecond at the motors' top speed (over 4 s of edges in hand).
#ifndef W2R_QUADRATURE_H
#define W2R_QUADRATURE_H

#include <stdint.h>

#include "w2r_board.h"

namespace w2r {

class Quadrature {
public:
    Quadrature() : raw_(0), errors_(0), last_(0), base_(0), raw_base_(0) {}

    // Latch the current levels without counting (at start-up).
    void init(bool a, bool b) { last_ = code(a, b); }

    // ISR context; inlined into the port handlers, so the handler calls no
    // function and saves only the registers it uses.
    __attribute__((always_inline)) void edge(bool a, bool b) {
        uint8_t now = code(a, b);
        uint8_t prev = last_;
        if (now == prev) return;  // the other channel's ISR already saw it
        last_ = now;
        int8_t d = step(prev, now);
        if (d == 0) {
            if (errors_ != 0xFFFFu) errors_ = errors_ + 1;
        } else {
            raw_ = (uint16_t)(raw_ + (uint16_t)(int16_t)d);
        }
    }

    // ISR context, 2x / 1x decoding: an edge of A (both edges, or rising
    // only for 1x; the interrupt configuration decides). 1x counts rising
    // edges only, so A is high by definition there: B alone gives the sense.
    // rising_only is the leg's decoding == 1, a constant where the port
    // handler is compiled for one leg (no load and test of a member per edge).
    __attribute__((always_inline)) void a_edge(bool a, bool b, bool rising_only) {
        if (rising_only) a = true;
        a_step(a != b);
    }
    // The same with the sense already decided (forward: A differs from B
    // just after A's edge); a handler with both lines on one port gets it
    // from one xor of the port byte.
    __attribute__((always_inline)) void a_step(bool forward) {
        // An increment or a decrement of the loaded count, not the sum
        // with a +-1: fewer registers for the handler to save.
        uint16_t c = raw_;
        if (forward) {
            ++c;
        } else {
            --c;
        }
        raw_ = c;
    }

    // Loop context.
    int32_t count(Board& b) const {
        CriticalSection cs(b);
        return count_locked();
    }
    // For a caller that already holds a CriticalSection (reading both legs
    // under one costs half the interrupt toggling of two count() calls).
    int32_t count_locked() const { return base_ + (int16_t)(uint16_t)(raw_ - raw_base_); }
    // The inner tick's read in two halves: the interrupt's counter under the
    // caller's critical section (two loads), then, interrupts on again, the
    // count with those edges folded into the 32-bit base (see above).
    uint16_t raw_locked() const { return raw_; }
    int32_t fold(uint16_t raw) {
        base_ += (int16_t)(uint16_t)(raw - raw_base_);
        raw_base_ = raw;
        return base_;
    }
    uint16_t errors_locked() const { return errors_; }
    // Where the interrupt's count lives: the ATmega4809's port handlers in
    // assembly (firmware/src/w2r_encoder_ports.h) step it there.
    volatile uint16_t* raw_address() { return &raw_; }
    uint16_t errors(Board& b) const {
        CriticalSection cs(b);
        return errors_;
    }
    void zero(Board& b) { set(b, 0); }
    // Homing: the count becomes the stop's angle.
    void set(Board& b, int32_t counts) {
        CriticalSection cs(b);
        base_ = counts;
        raw_base_ = raw_;
    }

    // Gray-code step between two different states: +1, -1, or 0 (illegal).
    __attribute__((always_inline)) static int8_t step(uint8_t prev, uint8_t now) {
        // Position along the forward cycle 00 -> 10 -> 11 -> 01 for codes
        // A<<1|B = 0, 1, 2, 3.
        static const uint8_t POS[4] = {0, 3, 1, 2};
        uint8_t diff = (uint8_t)((POS[now] - POS[prev]) & 3);
        return diff == 1 ? 1 : diff == 3 ? -1 : 0;
    }

private:
    static uint8_t code(bool a, bool b) { return (uint8_t)((a ? 2 : 0) | (b ? 1 : 0)); }

    volatile uint16_t raw_;  // the interrupt's count, modulo 2^16
    volatile uint16_t errors_;
    volatile uint8_t last_;
    int32_t base_;       // loop context: the count at the last fold
    uint16_t raw_base_;  // raw_ at the last fold
};

}  // namespace w2r

#endif
