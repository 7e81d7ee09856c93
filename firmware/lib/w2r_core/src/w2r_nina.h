// The NINA-W102 (nina-fw) SPI protocol, without waiting: our own driver of
// the protocol WiFiNINA 1.9.1 speaks (src/utility/spi_drv.cpp, wifi_spi.h),
// not the library. WiFiNINA busy-waits on the module's ready line (every
// command: up to 5 ms after the select, unbounded for the reply) and selects
// through SPI.beginTransaction(SPISettings(...)), which on the megaAVR core
// loads uninitialised bytes into SPI0 (core issue 106, design.md); the
// control loop can afford neither. Here a command is one transfer and its
// reply another, each started only when the ready line is already LOW, at
// most one per poll() (one loop() pass), so a pass spends at most one short
// transfer (<= ~140 bytes at 8 MHz) on the module and never waits for it.
//
// Frames: START 0xE0, command, parameter count, each parameter as its
// length (one byte; two for the data commands) and bytes, END 0xEE. The
// reply sets the command's top bit; 0xEF means an unknown command.
#ifndef W2R_NINA_H
#define W2R_NINA_H

#include <stdint.h>

#include "w2r_board.h"

namespace w2r {
namespace nina {

// variants/uno2018/pins_arduino.h
const uint8_t GPIO0_PIN = 28;  // "data waiting" once the module runs
const uint8_t RESETN_PIN = 29;
const uint8_t CS_PIN = 35;
const uint8_t ACK_PIN = 36;    // LOW: the module has a transfer queued

// wifi_spi.h
enum : uint8_t {
    SET_PASSPHRASE = 0x11, SET_POWER_MODE = 0x17, GET_CONN_STATUS = 0x20, GET_CURR_RSSI = 0x25,
    START_SERVER_TCP = 0x28, AVAIL_DATA_TCP = 0x2B, START_CLIENT_TCP = 0x2D, GET_FW_VERSION = 0x37,
    SEND_DATA_UDP = 0x39, GET_REMOTE_DATA = 0x3A, GET_SOCKET = 0x3F, GET_DATABUF_TCP = 0x45, INSERT_DATABUF = 0x46,
};
const uint8_t WL_CONNECTED = 3;

// The largest command built in cmd_: the announce's INSERT_DATABUF (its
// header and the identify frame, 85 bytes); a batch's bytes go as a tail().
const uint8_t CMD_MAX = 96;
const uint8_t REPLY_MAX = 72; // parameters of the largest reply we read (GET_DATABUF of 64)

class Link {
public:
    Link()
        : phase_(IDLE), cmd_len_(0), cmd_id_(0), last_len_(0), tail_(0), tail_n_(0), end_(0), rep_len_(0), ok_(false),
          since_us_(0) {}
    // Build a command: begin(), then params (8- or 16-bit lengths), then start().
    void begin(uint8_t cmd, uint8_t nparams);
    void param(const uint8_t* p, uint8_t n);
    void param16(const uint8_t* p, uint8_t n);
    void append(const uint8_t* p, uint8_t n);  // more bytes of the last param16
    // The last param16's last bytes, clocked out from p where they lie (not
    // copied into the command) and, like the command's, spent: what comes
    // back lands over them. p must hold them until poll() sent them.
    void tail(uint8_t* p, uint8_t n);
    void start(uint32_t now_us);
    // One step: the command or the reply transfer when the module is ready.
    // Returns true when a reply has just been read (ok(): well formed).
    bool poll(Board& b, uint32_t now_us);
    bool busy() const { return phase_ != IDLE; }
    // Microseconds since the command was started (the caller's time-out).
    uint32_t waited(uint32_t now_us) const { return now_us - since_us_; }
    void abort() { phase_ = IDLE; }
    bool ok() const { return ok_; }
    // Reply parameters as read: count, then each as length + bytes (data
    // replies: two length bytes, big-endian).
    const uint8_t* reply() const { return rep_; }
    uint8_t reply_len() const { return rep_len_; }
    uint8_t cmd() const { return cmd_id_; }

private:
    enum Phase { IDLE, SEND, AWAIT };
    void read_reply(Board& b);
    uint8_t phase_;
    uint8_t cmd_[CMD_MAX];
    uint8_t cmd_len_;
    uint8_t cmd_id_;  // cmd_[1] until the transfer overwrites the frame
    uint8_t last_len_;  // where the last param16's length byte is
    uint8_t* tail_;  // tail(): clocked out after cmd_, then end_
    uint8_t tail_n_;
    uint8_t end_;
    uint8_t rep_[REPLY_MAX];
    uint8_t rep_len_;
    bool ok_;
    uint32_t since_us_;
};

}  // namespace nina
}  // namespace w2r

#endif
