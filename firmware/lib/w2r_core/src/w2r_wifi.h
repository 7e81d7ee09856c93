// The WiFi link over the NINA-W102 (w2r_nina.h): a state machine run once
// per loop() pass after the controller, one SPI transfer at most per pass.
//   reset the module (10 ms low, 750 ms boot, as WiFiNINA's SpiDrv::begin
//   times it) -> join (setPassPhrase) -> poll the status until connected ->
//   noLowPowerMode (the default power save makes round trips ~170 ms) ->
//   a UDP socket on WIFI_PORT -> up: telemetry out, datagrams in, status
//   and RSSI once a second; a status other than connected is "lost" and a
//   rejoin follows; a module that does not answer within REPLY_TIMEOUT_US
//   (nina-hang) is reset, the control loop never waits for it.
// Telemetry: the serial stream's frames as they are (same layout, CRC and
// sequence numbers; tee() takes them from the board's serial_write), whole
// frames only, batched into one datagram every SEND_PERIOD_US: the module
// lets a packet leave only every ~20 ms and loses faster ones (WiFiNINA
// issue 192), so 100 frames/s travel as ~20 packets/s of ~5 frames. They go
// to the host whose authenticated datagram came last (while none came for
// AUTH_HOLD_US: whoever sent one, so a monitor without the key can watch).
//
// Datagrams (docs/wifi.md): robot -> host: a header (HDR_BYTES: 'W', kind 0
// batch / 1 announce, state, RSSI, refused tag u16, refused replay u16,
// little-endian) and whole frames; host -> robot: counter u32 LE, one
// command frame, its Chaskey-12 tag (w2r_mac.h) over counter and frame. A
// command is taken only with the right tag and a counter above the last
// one taken; anything else is refused and counted, except a bare
// identify_req frame: a watcher asking who this is, answered with the
// identify frame (in sequence, from the controller) at most every
// IDENT_EVERY_US, and never a command.
#ifndef W2R_WIFI_H
#define W2R_WIFI_H

#include <stddef.h>
#include <stdint.h>

#include "w2r_board.h"
#include "w2r_mac.h"
#include "w2r_nina.h"
#include "w2r_protocol.h"
#include "w2r_wifi_config.h"

namespace w2r {

// The network and key stored over USB (WifiConfig): the network in the
// USERROW (ssid_len, pass_len, their bytes, 0xFF up to CRC-16 at 62), the key
// in slot 1's EEPROM tail (240-255) with its CRC-16 in slot 0's (124-125).
// Written after the value is in force, key before its CRC: a power cut
// mid-way leaves a CRC that fails, the build's value in force again.
class Wifi : public WifiConfig {
public:
    enum State : uint8_t { OFF = proto::WIFI_OFF, JOINING = proto::WIFI_JOINING, UP = proto::WIFI_UP, LOST = proto::WIFI_LOST };
    // bytes: thirteen telemetry frames: 50 ms of them, the ~10 ms a send
    // takes, and the once-a-second announce that makes the next batch wait a
    // period (the announce's 50 ms more)
#ifndef __AVR_ATmega328P__
    static const uint16_t BATCH_MAX = 13 * 64;
#else
    // The proxy has no link (main.cpp); only its cycle benchmark builds one,
    // to time tee() and the driver, and its 2 KB of RAM take seven frames.
    static const uint16_t BATCH_MAX = 7 * 64;
#endif
    // 20 packets/s of ~5 frames, under the module's ~50/s (a packet every
    // ~20 ms): a packet's fixed cost on the AVR (its START_CLIENT_TCP,
    // SEND_DATA_UDP, their replies, and a short last INSERT_DATABUF) is paid
    // half as often as at 25 ms (bench/bench_avr_cycles.py); a frame waits
    // up to 50 ms on the robot, which a monitor or a fit does not notice.
    static const uint32_t SEND_PERIOD_US = 50000;
    static const uint32_t REPLY_TIMEOUT_US = 100000;
    static const uint32_t ANNOUNCE_US = 1000000;
    // The announce goes to every host on the network (255.255.255.255) at
    // this port, where `w2r-host ports` listens; not the robot's own port,
    // so a host tool on the robot's port never takes it for a reply.
    static const uint16_t ANNOUNCE_PORT = 4211;
    static const uint32_t REPORT_US = 1000000;  // the wifi frame into the serial stream
    static const uint32_t AUTH_HOLD_US = 3000000;  // above the host's heartbeat period
    static const uint32_t IDENT_EVERY_US = 250000;
    static const uint8_t HDR_BYTES = 12;
    static const uint8_t MAGIC = 'W';

    Wifi();
    // Placement construction, as the controller's (main.cpp's setup()).
    static void* operator new(size_t, void* where) { return where; }
    void begin(Board& b);
    // eeprom_free: nothing else has bytes in the EEPROM's page buffer (the
    // parameter store is idle), so the replay counter's mark may be written.
    void poll(Board& b, bool eeprom_free = true);
    // Bytes the controller wrote to the serial link (whole frames in order).
    void tee(const uint8_t* data, uint8_t len);

    uint8_t state() const { return state_; }
    int8_t rssi() const { return rssi_; }
    uint16_t module_resets() const { return resets_; }
    uint16_t packets_sent() const { return sent_; }
    uint16_t refused() const { return refused_tag_; }
    uint16_t replays() const { return refused_replay_; }
    // A command that passed the tag and counter, once: type, seq, payload.
    bool command(uint8_t& type, uint8_t& seq, const uint8_t*& payload, uint8_t& len);
    // A watcher asked for the identify frame (once per request).
    bool identify_wanted() {
        const bool w = ident_wanted_;
        ident_wanted_ = false;
        return w;
    }
    uint16_t batch_dropped() const { return dropped_; }
    uint32_t counter() const { return counter_; }
    // Replays across a restart: counters up to the mark are refused after
    // one. A command whose counter passes the mark waits until a new mark,
    // COUNTER_BLOCK above it, is in the EEPROM (~4 ms); so the EEPROM is
    // written once per block of commands or per host session (the host's
    // counter starts from its clock), alternating two records.
    static const uint32_t COUNTER_BLOCK = 4096;
    static const uint8_t COUNTER_AT = proto::EEPROM_SLOT_BYTES - proto::EEPROM_WIFI_TAIL;  // slot 0's tail
    static const uint8_t COUNTER_RECORD = 6;  // u32 mark, CRC-16
    uint32_t counter_mark() const { return mark_; }
    static const uint16_t NETWORK_AT = Board::USERROW_AT;
    static const uint8_t KEY_AT = 240;
    static const uint8_t KEY_CRC_AT = COUNTER_AT + 2 * COUNTER_RECORD;  // 124
    static_assert(KEY_CRC_AT + 2 <= proto::EEPROM_SLOT_BYTES, "slot 0's tail holds the marks and the key's CRC");
    static_assert(KEY_AT >= proto::EEPROM_BYTES - proto::EEPROM_WIFI_TAIL, "the key lies in slot 1's tail");

    uint8_t stage(uint8_t offset, const uint8_t* bytes, uint8_t n) override;
    uint8_t join(uint8_t ssid_len, uint8_t pass_len) override;
    uint8_t take_key() override;
    uint8_t forget() override;
    // The wifi frame (proto::Wifi) when one is due (a change of state or
    // RSSI, or REPORT_US since the last): its payload into p, its length;
    // 0: none due. reported() once the controller queued it.
    uint8_t report(uint8_t* p) const;
    void reported() {
        reported_state_ = state_;
        reported_rssi_ = rssi_;
        last_report_ = now_;
    }

private:
    enum Step : uint8_t {
        S_RESET, S_BOOT, S_JOIN, S_STATUS, S_POWER, S_SOCKET, S_BIND, S_IDLE,
        S_BEGIN_PACKET, S_INSERT, S_SEND, S_AVAIL, S_REMOTE, S_READ, S_VERIFY, S_CHECK, S_RSSI, S_WAIT_REJOIN
    };
    void next_action(Board& b, uint32_t now);
    void on_reply(Board& b, uint32_t now);
    void restart(Board& b, uint32_t now);
    void cmd_socket(uint8_t cmd, uint32_t now);
    uint8_t reply_byte() const;  // the first parameter's first byte
    void start_packet(uint8_t kind, uint32_t now);
    void datagram(const uint8_t* d, uint16_t n, uint32_t now);
    void take_sender();
    void drop_sent();
    void load_mark(Board& b);
    void load_stored(Board& b);
    void persist_step(Board& b, bool eeprom_free);
    // A page's worth of bytes for the NVM (src null: erased, 0xFF); kind 1:
    // the counter's mark (the held command goes when it has landed).
    bool queue(uint16_t at, uint8_t n, const uint8_t* src, uint8_t kind = 0);
    void build_network();  // ssid_ / pass_ from the build

    nina::Link link_;
    uint8_t step_;
    uint8_t state_;
    int8_t rssi_;
    uint8_t sock_;
    uint32_t t_;          // when the current step began
    uint32_t last_send_;
    uint32_t last_check_;
    uint8_t host_ip_[4];
    uint8_t host_port_[2];  // big-endian, as the module gives it
    bool host_known_;
    uint8_t from_ip_[4], from_port_[2];  // the sender of the datagram being read
    uint16_t avail_;
    uint8_t verify_len_;  // S_VERIFY: the datagram's bytes in the link's reply
    // Batch: bytes [0, committed_) are whole frames; [committed_, len_) a
    // frame still arriving; skip_ > 0: the rest of a frame that did not fit.
    uint8_t batch_[BATCH_MAX];
    uint16_t len_, committed_, sending_, sent_pos_;
    uint8_t frame_left_;  // bytes of the current frame still to come (0: at a boundary)
    uint8_t skip_;
    uint16_t resets_, sent_, refused_tag_, refused_replay_, dropped_;
    // The packet being built: its header, then [0, sending_) of the batch
    // (kind 0) or the identify frame (kind 1).
    uint8_t hdr_[HDR_BYTES];
    uint8_t kind_;
    bool hdr_sent_;
    bool host_authed_;
    uint32_t last_announce_;
    uint8_t ident_[proto::MAX_FRAME];
    uint8_t ident_len_;
    Chaskey mac_;
    bool keyed_;
    uint32_t counter_;  // the last counter taken
    uint32_t mark_;     // in the EEPROM: counters up to it are refused after a restart
    uint32_t want_mark_;
    uint8_t mark_rec_;  // the record the next mark goes to (0, 1)
    bool cmd_held_;     // cmd_ waits for its mark
    struct Job {
        uint16_t at;
        uint8_t n, kind;
        const uint8_t* src;
    };
    static const uint8_t JOBS = 4;
    Job jobs_[JOBS];
    uint8_t njobs_;
    bool writing_;      // jobs_[0]'s erase-write is running
    uint8_t mark_buf_[COUNTER_RECORD];
    uint8_t stage_[64];
    uint8_t row_[64];   // the USERROW's image
    uint8_t key_[16], key_crc_[2];
    uint8_t ssid_[32], pass_[63];
    uint8_t ssid_len_, pass_len_;
    bool rejoin_;       // the network changed: restart the module
    uint8_t cmd_[proto::MAX_FRAME];
    bool cmd_ready_;
    bool ident_wanted_;
    uint32_t last_auth_;   // the last authenticated datagram
    uint32_t last_ident_;  // the last watcher's identify answered
    uint32_t now_;         // poll()'s clock reading
    uint32_t last_report_;
    uint8_t reported_state_;
    int8_t reported_rssi_;
};

}  // namespace w2r

#endif
