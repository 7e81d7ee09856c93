// Cycle benchmark of the WiFi link's work on the ATmega328P proxy (16 MHz),
// run under simavr by bench/bench_avr_cycles.py beside avr_cycles.cpp (the
// two do not fit the 328P's 32 KB together). The firmware's own code:
// Wifi::tee of a telemetry frame, the NINA driver's command build + one
// transfer (w2r_nina.h) for the commands a packet and a received command
// take, the reply reads, and the Chaskey-12 tag + CRC check of a command
// datagram (w2r_mac.h, w2r_frame.h). The board answers the ready line low
// and a scripted reply; SPI bus time is added by the script per byte, as
// for the IMU. Results: "W2R <name> <count> <min> <mean> <max>" and
// "W2R <name>_bytes <n>" (SPI bytes of a section).
#include <Arduino.h>
#include <avr/sleep.h>

#include <new>

#include "../src/w2r_usart.h"
#include "bench_console.h"
#include "w2r_frame.h"
#include "w2r_mac.h"
#include "w2r_nina.h"
#include "w2r_protocol.h"
#include "w2r_units.h"
#include "w2r_wifi.h"

namespace {

class NinaBenchBoard : public w2r::Board {
public:
    uint32_t micros() override { return 0; }
    void irq_disable() override {}
    void irq_enable() override {}
    void imu_select() override {}
    void imu_deselect() override {}
    // As main.cpp on the megaAVR: the select a port store, SPI0 set up once
    // per select (two register stores) stood in by PORTC.
    void spi_select(uint8_t) override { PORTC &= (uint8_t)~_BV(1); }
    void spi_deselect(uint8_t) override { PORTC |= _BV(1); }
    uint8_t spi_transfer(uint8_t out) override {
        ++bytes;
        (void)out;
        return reply && pos < reply_len ? reply[pos++] : 0;
    }
    // main.cpp's SPI.transfer(buf, n): bus time added by the script per byte.
    void spi_exchange(uint8_t* buf, uint8_t n) override {
        bytes = (uint16_t)(bytes + n);
        for (uint8_t i = 0; i < n; ++i) buf[i] = reply && pos < reply_len ? reply[pos++] : 0;
    }
    void pin_write(uint8_t, bool) override {}
    // The ready line: low (a transfer queued); a port read as main.cpp's VPORTF.IN.
    bool pin_read(uint8_t) override { return ((PIND & _BV(3)) != 0) == ready_high; }
    void pwm_write(uint8_t, uint8_t) override {}
    int serial_read() override { return -1; }
    int serial_room() override { return 63; }
    void serial_write(const uint8_t*, uint8_t) override {}

    const uint8_t* reply = 0;
    uint8_t reply_len = 0, pos = 0;
    uint16_t bytes = 0;
    bool ready_high = true;  // PD3 reads low here: "ready" (a transfer queued)
};

NinaBenchBoard board;

}  // namespace

W2R_USART_ISRS

namespace {

using w2r_bench::Console;
using w2r_bench::Stat;
Console con;

inline void t_start() {
    noInterrupts();
    TIFR1 = _BV(TOV1);
    TCNT1 = 0;
}
inline uint32_t t_stop() {
    uint16_t t = TCNT1;
    uint32_t c = t;
    if (TIFR1 & _BV(TOV1)) c += 65536UL;
    interrupts();
    return c;
}

void report(const __FlashStringHelper* name, const Stat& s, uint16_t bytes) {
    con.print(F("W2R "));
    con.print(name);
    con.sp();
    con.print(s.n);
    con.sp();
    con.print(s.lo);
    con.sp();
    con.print(s.n ? s.sum / s.n : 0);
    con.sp();
    con.print(s.hi);
    con.nl();
    con.print(F("W2R "));
    con.print(name);
    con.print(F("_bytes "));
    con.print(bytes);
    con.nl();
    con.flush();
}

// Here rather than in avr_cycles.cpp, whose controller fills the 328P: the
// check needs the chip, not the controller.
// The inline-asm 16x16->32 products (w2r_units.h) against gcc's own
// (libgcc's __mulhisi3 family, another implementation) over the operand
// edges and a pseudo-random sweep; the count of mismatches is reported.
__attribute__((noinline)) uint32_t c_ss(int16_t a, int16_t b) { return (uint32_t)((int32_t)a * (int32_t)b); }
__attribute__((noinline)) uint32_t c_su(int16_t a, uint16_t b) { return (uint32_t)((int32_t)a * (int32_t)b); }
__attribute__((noinline)) uint32_t c_uu(uint16_t a, uint16_t b) { return (uint32_t)a * (uint32_t)b; }

uint32_t mul_mismatches() {
    static const uint16_t EDGE[] = {0, 1, 2, 0x7F, 0x80, 0xFF, 0x100, 0x7FFF, 0x8000, 0x8001, 0xFF00, 0xFFFE, 0xFFFF};
    uint32_t bad = 0;
    uint16_t x = 0xACE1u;
    for (uint16_t i = 0; i < 3000 + 13 * 13; ++i) {
        uint16_t a, b;
        if (i < 13 * 13) {
            a = EDGE[i / 13];
            b = EDGE[i % 13];
        } else {
            x = (uint16_t)((x >> 1) ^ (-(x & 1u) & 0xB400u));  // 16-bit Galois LFSR
            a = x;
            x = (uint16_t)((x >> 1) ^ (-(x & 1u) & 0xB400u));
            b = x;
        }
        if ((uint32_t)w2r::mul_ss((int16_t)a, (int16_t)b) != c_ss((int16_t)a, (int16_t)b)) ++bad;
        if ((uint32_t)w2r::mul_su((int16_t)a, b) != c_su((int16_t)a, b)) ++bad;
        if (w2r::mul_uu(a, b) != c_uu(a, b)) ++bad;
    }
    return bad;
}

uint8_t wifi_mem[sizeof(w2r::Wifi)];
uint8_t data[128];
// The driver measured below lives where the Wifi of the tee section was
// (done by then): on the stack, beside that Wifi, the 328P's 2 KB ran out.
static_assert(sizeof(w2r::nina::Link) <= sizeof wifi_mem, "the Link fits the Wifi's room");
w2r::nina::Link& fresh_link() { return *new (wifi_mem) w2r::nina::Link(); }

// One command built and sent (the ready line low: one poll, one transfer).
__attribute__((noinline)) void measure_send(const __FlashStringHelper* name, uint8_t cmd, uint8_t n, uint32_t bias) {
    Stat s = {0, 0, 0, 0};
    w2r::nina::Link& link = fresh_link();
    uint8_t sock = 0;
    for (int i = 0; i < 20; ++i) {
        board.reply = 0;
        board.bytes = 0;
        t_start();
        link.begin(cmd, n ? 2 : 1);
        link.param16(&sock, 1);
        if (n) link.param16(data, n);
        link.start(0);
        link.poll(board, 0);
        s.add(t_stop() - bias);
    }
    report(name, s, board.bytes);
}

// A reply read (the command sent first, untimed).
__attribute__((noinline)) void measure_reply(const __FlashStringHelper* name, uint8_t cmd, const uint8_t* rep,
                                             uint8_t len, uint32_t bias) {
    Stat s = {0, 0, 0, 0};
    w2r::nina::Link& link = fresh_link();
    uint8_t sock = 0;
    for (int i = 0; i < 20; ++i) {
        board.reply = 0;
        link.begin(cmd, 1);
        link.param(&sock, 1);
        link.start(0);
        link.poll(board, 0);
        board.reply = rep;
        board.reply_len = len;
        board.pos = 0;
        board.bytes = 0;
        t_start();
        link.poll(board, 0);
        s.add(t_stop() - bias);
    }
    report(name, s, board.bytes);
}

}  // namespace

void setup() {
    w2r::usart::begin(115200);
    TCCR1A = 0;
    TCCR1B = _BV(CS10);
    Stat zero = {0, 0, 0, 0};
    for (int i = 0; i < 10; ++i) {
        t_start();
        zero.add(t_stop());
    }
    const uint32_t bias = zero.lo;
    pinMode(15, OUTPUT);  // PC1: the NINA's select here
    for (uint8_t i = 0; i < sizeof data; ++i) data[i] = (uint8_t)(i * 13 + 5);

    // A telemetry frame into the batch (whole frames, a fresh link every
    // four so that each one is appended, not skipped).
    {
        uint8_t p[w2r::proto::TELEMETRY_SIZE];
        for (uint8_t i = 0; i < sizeof p; ++i) p[i] = (uint8_t)(i * 3);
        uint8_t frame[w2r::proto::MAX_FRAME];
        const uint8_t n = w2r::build_frame(w2r::proto::MSG_TELEMETRY, 7, p, sizeof p, frame);
        Stat tee = {0, 0, 0, 0};
        w2r::Wifi* wifi = 0;
        for (int i = 0; i < 40; ++i) {
            if (i % 4 == 0) wifi = new (wifi_mem) w2r::Wifi();
            t_start();
            wifi->tee(frame, n);
            tee.add(t_stop() - bias);
        }
        report(F("wifi_tee_frame"), tee, 0);
    }
    // A command datagram's check: the tag over counter + set_param frame
    // (15 bytes, one block) and the frame's CRC.
    {
        w2r::Chaskey mac;
        mac.set_key(data);
        uint8_t tag[w2r::Chaskey::TAG_BYTES];
        Stat s = {0, 0, 0, 0};
        volatile uint16_t crc = 0;
        for (int i = 0; i < 20; ++i) {
            data[0] = (uint8_t)i;
            t_start();
            mac.mac(data, 15, tag);
            crc = w2r::crc16(data + 5, 9);
            s.add(t_stop() - bias);
        }
        (void)crc;
        report(F("wifi_command_check"), s, 0);
        Stat two = {0, 0, 0, 0};
        for (int i = 0; i < 20; ++i) {
            t_start();
            mac.mac(data, 31, tag);
            two.add(t_stop() - bias);
        }
        report(F("wifi_mac_2_blocks"), two, 0);
    }
    measure_send(F("nina_insert_128"), w2r::nina::INSERT_DATABUF, 128, bias);
    measure_send(F("nina_command_small"), w2r::nina::SEND_DATA_UDP, 0, bias);
    static const uint8_t R1[] = {0xE0, 0xB9, 1, 1, 1, 0xEE, 0, 0};
    measure_reply(F("nina_reply_small"), w2r::nina::SEND_DATA_UDP, R1, sizeof R1, bias);
    // GET_DATABUF's reply with a set_param datagram (27 bytes: counter,
    // 11-byte frame, 8-byte tag ... padded): the largest a command brings.
    static uint8_t R2[6 + 27 + 1];
    R2[0] = 0xE0;
    R2[1] = 0xC5;
    R2[2] = 1;
    R2[3] = 0;
    R2[4] = 27;
    for (uint8_t i = 0; i < 27; ++i) R2[5 + i] = (uint8_t)i;
    R2[5 + 27] = 0xEE;
    measure_reply(F("nina_reply_datagram"), w2r::nina::GET_DATABUF_TCP, R2, sizeof R2, bias);
    con.print(F("W2R mulcheck "));
    con.print(mul_mismatches());
    con.nl();
    con.print(F("W2R end"));
    con.nl();
    con.flush();
    noInterrupts();
    sleep_enable();
    sleep_cpu();
}

void loop() {}
