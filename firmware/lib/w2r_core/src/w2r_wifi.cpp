#include "w2r_wifi.h"

#include <string.h>

#include "w2r_frame.h"
#include "w2r_protocol.h"

// The network to join, the key and the robot's UDP port: from the spec's
// wifi section (`!secret NAME`), which w2r-codegen resolves from
// secrets.yaml into w2r_secrets.h beside the generated files (never
// committed, codegen/wifi.py), else a build's -DW2R_WIFI_SSID=... or the
// twin's defaults below. The password never comes from gait.yaml itself.
#if defined(__has_include)
#if __has_include("w2r_secrets.h")
#include "w2r_secrets.h"
#endif
#endif
#ifndef W2R_WIFI_SSID
#define W2R_WIFI_SSID "walk2roll"
#endif
#ifndef W2R_WIFI_PASS
#define W2R_WIFI_PASS "walk2roll-twin"
#endif
#ifndef W2R_WIFI_PORT
#define W2R_WIFI_PORT 4210
#endif

namespace w2r {

namespace {
const uint32_t RESET_LOW_US = 10000;    // SpiDrv::begin: reset held 10 ms
const uint32_t BOOT_US = 750000;        // ... then 750 ms before the first command
const uint32_t STATUS_PERIOD_US = 250000;
const uint32_t JOIN_TIMEOUT_US = 15000000;
const uint32_t CHECK_PERIOD_US = 1000000;
const uint32_t REJOIN_US = 2000000;
// INSERT_DATABUF bytes per transfer: nina-fw takes up to its 4 KiB SPI
// buffer in one (WiFiNINA sends a whole write() so). Each transfer and its
// reply cost ~1,100 cycles on the 4809 besides the bytes, so a 5-frame
// batch goes in three, not six; a 128-byte one (~4,100 cycles, 256 us) is
// the dearest poll, a little above a command's tag check (~3,700), and
// the worst loop() pass with it keeps the 1 kHz tick (bench_avr_cycles.py).
const uint8_t CHUNK = 128;
static_assert(9 + Wifi::HDR_BYTES + proto::MAX_FRAME + 1 <= nina::CMD_MAX,
              "the announce's INSERT_DATABUF (header and identify frame) fits the link's command buffer");
const char SSID[] = W2R_WIFI_SSID;
const char PASS[] = W2R_WIFI_PASS;
const uint16_t PORT = W2R_WIFI_PORT;
// The command key: 16 bytes from the build (-DW2R_WIFI_KEY=0x..,0x..,...,
// generated from secrets, never from gait.yaml). Without one the robot
// takes no command over WiFi at all; the HIL's twin alone has a fixed,
// public key (docs/wifi.md) so that tests and the demo can command it.
#if defined(W2R_WIFI_KEY)
const uint8_t KEY[16] = {W2R_WIFI_KEY};
const bool KEYED = true;
#elif !defined(__AVR__)
const uint8_t KEY[16] = {'w', '2', 'r', '-', 't', 'w', 'i', 'n', '-', 'k', 'e', 'y', '-', '0', '0', '0'};
const bool KEYED = true;
#else
const uint8_t KEY[16] = {0};
const bool KEYED = false;
#endif
const uint8_t CTR_BYTES = 4;
}  // namespace

Wifi::Wifi()
    : step_(S_RESET), state_(OFF), rssi_(0), sock_(0), t_(0), last_send_(0), last_check_(0), host_known_(false),
      avail_(0), verify_len_(0), len_(0), committed_(0), sending_(0), sent_pos_(0), frame_left_(0), skip_(0), resets_(0), sent_(0),
      refused_tag_(0), refused_replay_(0), dropped_(0), kind_(0), hdr_sent_(false), host_authed_(false),
      last_announce_(0), ident_len_(0), keyed_(KEYED), counter_(0), mark_(0), want_mark_(0), mark_rec_(0),
      cmd_held_(false), njobs_(0), writing_(false), ssid_len_(0), pass_len_(0), rejoin_(false),
      cmd_ready_(false),
      ident_wanted_(false), last_auth_(0), last_ident_(0), now_(0), last_report_(0), reported_state_(0xFF),
      reported_rssi_(0) {
    mac_.set_key(KEY);
    build_network();
}

void Wifi::build_network() {
    ssid_len_ = (uint8_t)(sizeof SSID - 1);
    pass_len_ = (uint8_t)(sizeof PASS - 1);
    memcpy(ssid_, SSID, ssid_len_);
    memcpy(pass_, PASS, pass_len_);
}

// The network and the key stored over USB, where their CRCs hold.
void Wifi::load_stored(Board& b) {
    for (uint8_t i = 0; i < sizeof row_; ++i) row_[i] = b.eeprom_read((uint16_t)(NETWORK_AT + i));
    const uint16_t crc = crc16(row_, 62);
    const uint8_t sl = row_[0], pl = row_[1];
    if ((uint8_t)crc == row_[62] && (uint8_t)(crc >> 8) == row_[63] && sl >= 1 && sl <= sizeof ssid_ &&
        pl <= sizeof pass_ && sl + pl <= proto::WIFI_NETWORK_BYTES) {
        ssid_len_ = sl;
        pass_len_ = pl;
        memcpy(ssid_, row_ + 2, sl);
        memcpy(pass_, row_ + 2 + sl, pl);
    }
    for (uint8_t i = 0; i < 16; ++i) key_[i] = b.eeprom_read((uint16_t)(KEY_AT + i));
    const uint16_t kc = crc16(key_, 16);
    if ((uint8_t)kc == b.eeprom_read(KEY_CRC_AT) && (uint8_t)(kc >> 8) == b.eeprom_read(KEY_CRC_AT + 1)) {
        mac_.set_key(key_);
        keyed_ = true;
    }
}

bool Wifi::queue(uint16_t at, uint8_t n, const uint8_t* src, uint8_t kind) {
    if (njobs_ >= JOBS) return false;
    Job& j = jobs_[njobs_++];
    j.at = at;
    j.n = n;
    j.kind = kind;
    j.src = src;
    return true;
}

uint8_t Wifi::stage(uint8_t offset, const uint8_t* bytes, uint8_t n) {
    if (offset > sizeof stage_ - n) return proto::ACK_OUT_OF_RANGE;
    memcpy(stage_ + offset, bytes, n);
    return proto::ACK_OK;
}

uint8_t Wifi::join(uint8_t sl, uint8_t pl) {
    if (sl < 1 || sl > sizeof ssid_ || pl > sizeof pass_) return proto::ACK_OUT_OF_RANGE;
    if (sl + pl > proto::WIFI_NETWORK_BYTES) return proto::ACK_TOO_LONG;
    if (njobs_) return proto::ACK_BUSY;
    memset(row_, 0xFF, sizeof row_);
    row_[0] = sl;
    row_[1] = pl;
    memcpy(row_ + 2, stage_, (uint8_t)(sl + pl));
    const uint16_t crc = crc16(row_, 62);
    row_[62] = (uint8_t)crc;
    row_[63] = (uint8_t)(crc >> 8);
    memcpy(ssid_, stage_, sl);
    memcpy(pass_, stage_ + sl, pl);
    ssid_len_ = sl;
    pass_len_ = pl;
    memset(stage_, 0, sizeof stage_);
    queue(NETWORK_AT, sizeof row_, row_);
    rejoin_ = true;
    return proto::ACK_OK;
}

uint8_t Wifi::take_key() {
    if (njobs_) return proto::ACK_BUSY;
    memcpy(key_, stage_, 16);
    memset(stage_, 0, sizeof stage_);
    const uint16_t crc = crc16(key_, 16);
    key_crc_[0] = (uint8_t)crc;
    key_crc_[1] = (uint8_t)(crc >> 8);
    mac_.set_key(key_);
    keyed_ = true;
    queue(KEY_AT, 16, key_);
    queue(KEY_CRC_AT, 2, key_crc_);
    return proto::ACK_OK;
}

uint8_t Wifi::forget() {
    if (njobs_) return proto::ACK_BUSY;
    queue(KEY_CRC_AT, 2, 0);  // the CRC first: the key is void from then on
    queue(KEY_AT, 16, 0);
    queue(NETWORK_AT, sizeof row_, 0);
    memset(key_, 0, sizeof key_);
    mac_.set_key(KEY);
    keyed_ = KEYED;
    build_network();
    rejoin_ = true;
    return proto::ACK_OK;
}

void Wifi::begin(Board& b) {
    load_mark(b);
    load_stored(b);
    b.pin_write(nina::GPIO0_PIN, true);  // boot from flash, not the UART loader
    restart(b, b.micros());
}

// The newer of the two valid records (an erased or torn one fails its CRC).
void Wifi::load_mark(Board& b) {
    uint8_t r[COUNTER_RECORD];
    for (uint8_t k = 0; k < 2; ++k) {
        for (uint8_t i = 0; i < COUNTER_RECORD; ++i) r[i] = b.eeprom_read((uint8_t)(COUNTER_AT + k * COUNTER_RECORD + i));
        const uint16_t crc = crc16(r, 4);
        if ((uint8_t)crc != r[4] || (uint8_t)(crc >> 8) != r[5]) continue;
        const uint32_t m = (uint32_t)r[0] | ((uint32_t)r[1] << 8) | ((uint32_t)r[2] << 16) | ((uint32_t)r[3] << 24);
        if (m >= mark_) {
            mark_ = m;
            mark_rec_ = (uint8_t)(k ^ 1);  // the other one is written next
        }
    }
    counter_ = mark_;
}

// One job per write: its bytes into the page buffer and the erase-write
// started in one pass (nobody else's bytes are in the buffer: eeprom_free);
// when it has landed, the next. The counter's mark releases the held
// command.
void Wifi::persist_step(Board& b, bool eeprom_free) {
    if (b.eeprom_busy()) return;
    if (writing_) {
        writing_ = false;
        if (jobs_[0].kind == 1) {
            mark_ = want_mark_;
            mark_rec_ ^= 1;
            if (cmd_held_) {
                cmd_held_ = false;
                cmd_ready_ = true;
            }
        }
        --njobs_;
        for (uint8_t i = 0; i < njobs_; ++i) jobs_[i] = jobs_[i + 1];
    }
    if (njobs_ == 0 || !eeprom_free) return;
    const Job& j = jobs_[0];
    for (uint8_t i = 0; i < j.n; ++i) b.eeprom_buffer((uint16_t)(j.at + i), j.src ? j.src[i] : 0xFF);
    b.eeprom_commit();
    writing_ = true;
}

void Wifi::restart(Board& b, uint32_t now) {
    link_.abort();
    b.pin_write(nina::RESETN_PIN, false);
    step_ = S_RESET;
    if (state_ == UP) state_ = LOST;
    t_ = now;
}

uint8_t Wifi::reply_byte() const { return link_.reply_len() >= 3 ? link_.reply()[2] : 0; }

void Wifi::cmd_socket(uint8_t cmd, uint32_t now) {
    link_.begin(cmd, 1);
    link_.param(&sock_, 1);
    link_.start(now);
}

void Wifi::tee(const uint8_t* data, uint8_t n) {
    uint8_t i = 0;
    while (i < n) {
        if (skip_) {  // the rest of a frame that did not fit
            const uint8_t k = (uint8_t)(n - i) < skip_ ? (uint8_t)(n - i) : skip_;
            skip_ = (uint8_t)(skip_ - k);
            i = (uint8_t)(i + k);
            continue;
        }
        const uint8_t c = data[i];
        if (frame_left_ == 0) {  // a frame starts: SYNC (kept until its LEN tells its size)
            if (c == proto::SYNC) frame_left_ = 0xFF;
            ++i;
            continue;
        }
        if (frame_left_ == 0xFF) {  // LEN: whole frames only, or none of it
            const uint16_t total = (uint16_t)(proto::HEADER_BYTES + c + proto::CRC_BYTES);
            frame_left_ = 0;
            ++i;
            if (c > proto::MAX_PAYLOAD) continue;
            if (committed_ + total > BATCH_MAX) {
                skip_ = (uint8_t)(total - 2);
                ++dropped_;
                continue;
            }
            batch_[len_++] = proto::SYNC;
            batch_[len_++] = c;
            frame_left_ = (uint8_t)(total - 2);
            continue;
        }
        // The frame's body in one copy (a byte-at-a-time state machine cost
        // ~60 cycles a byte on the AVR).
        const uint8_t k = (uint8_t)(n - i) < frame_left_ ? (uint8_t)(n - i) : frame_left_;
        memcpy(batch_ + len_, data + i, k);
        len_ = (uint16_t)(len_ + k);
        i = (uint8_t)(i + k);
        frame_left_ = (uint8_t)(frame_left_ - k);
        if (frame_left_ == 0) {
            // The identify frame is kept for the announce.
            const uint8_t f = (uint8_t)(len_ - committed_);
            if (batch_[committed_ + 2] == proto::MSG_IDENTIFY && f <= sizeof ident_) {
                memcpy(ident_, batch_ + committed_, f);
                ident_len_ = f;
            }
            committed_ = len_;
        }
    }
}

void Wifi::start_packet(uint8_t kind, uint32_t now) {
    last_send_ = now;
    kind_ = kind;
    hdr_sent_ = false;
    sending_ = kind ? ident_len_ : committed_;
    sent_pos_ = 0;
    hdr_[0] = MAGIC;
    hdr_[1] = kind;
    hdr_[2] = state_;
    hdr_[3] = (uint8_t)rssi_;
    hdr_[4] = (uint8_t)refused_tag_;
    hdr_[5] = (uint8_t)(refused_tag_ >> 8);
    hdr_[6] = (uint8_t)refused_replay_;
    hdr_[7] = (uint8_t)(refused_replay_ >> 8);
    hdr_[8] = (uint8_t)counter_;  // a host starts above it
    hdr_[9] = (uint8_t)(counter_ >> 8);
    hdr_[10] = (uint8_t)(counter_ >> 16);
    hdr_[11] = (uint8_t)(counter_ >> 24);
    link_.begin(nina::START_CLIENT_TCP, 4);
    if (kind) {
        static const uint8_t ALL[4] = {255, 255, 255, 255};
        static const uint8_t AT[2] = {(uint8_t)(ANNOUNCE_PORT >> 8), (uint8_t)(ANNOUNCE_PORT & 0xFF)};
        link_.param(ALL, 4);
        link_.param(AT, 2);
    } else {
        link_.param(host_ip_, 4);
        link_.param(host_port_, 2);
    }
    link_.param(&sock_, 1);
    const uint8_t udp = 1;
    link_.param(&udp, 1);
    link_.start(now);
    step_ = S_BEGIN_PACKET;
}

// The packet's frames out of the batch: what arrived meanwhile moves down.
void Wifi::drop_sent() {
    memmove(batch_, batch_ + sending_, len_ - sending_);
    len_ = (uint16_t)(len_ - sending_);
    committed_ = (uint16_t)(committed_ - sending_);
    sending_ = 0;
}

void Wifi::take_sender() {
    memcpy(host_ip_, from_ip_, 4);
    memcpy(host_port_, from_port_, 2);
    host_known_ = true;
}

// A datagram from a host: counter, frame, tag.
void Wifi::datagram(const uint8_t* d, uint16_t n, uint32_t now) {
    const uint16_t min = CTR_BYTES + proto::HEADER_BYTES + proto::CRC_BYTES + Chaskey::TAG_BYTES;
    uint8_t tag[Chaskey::TAG_BYTES];
    uint8_t diff = 1;
    if (keyed_ && n >= min && n <= CTR_BYTES + proto::MAX_FRAME + Chaskey::TAG_BYTES) {
        const uint8_t body = (uint8_t)(n - Chaskey::TAG_BYTES);
        mac_.mac(d, body, tag);
        diff = 0;  // every byte compared: the time does not tell how much matched
        for (uint8_t i = 0; i < Chaskey::TAG_BYTES; ++i) diff |= (uint8_t)(tag[i] ^ d[body + i]);
    }
    if (diff) {
        // Nobody with the key lately: a watcher may have the telemetry.
        const bool unowned = !host_authed_ || now - last_auth_ > AUTH_HOLD_US;
        const uint8_t bare = proto::HEADER_BYTES + proto::CRC_BYTES;
        if (n == bare && d[0] == proto::SYNC && d[1] == 0 && d[2] == proto::MSG_IDENTIFY_REQ) {
            const uint16_t crc = crc16(d + 1, proto::HEADER_BYTES - 1);
            if ((uint8_t)crc == d[4] && (uint8_t)(crc >> 8) == d[5]) {
                if (unowned) take_sender();
                if (unowned && now - last_ident_ >= IDENT_EVERY_US) {
                    last_ident_ = now;
                    ident_wanted_ = true;
                }
                return;
            }
        }
        if (refused_tag_ != 0xFFFFu) ++refused_tag_;
        if (unowned) take_sender();
        return;
    }
    const uint32_t ctr = (uint32_t)d[0] | ((uint32_t)d[1] << 8) | ((uint32_t)d[2] << 16) | ((uint32_t)d[3] << 24);
    if (ctr <= counter_) {
        if (refused_replay_ != 0xFFFFu) ++refused_replay_;
        return;
    }
    counter_ = ctr;
    take_sender();
    host_authed_ = true;
    last_auth_ = now;
    // The frame as the serial parser would take it: SYNC, LEN matching the
    // datagram, good CRC (a host's bug, not an attack: the tag was right).
    const uint8_t* f = d + CTR_BYTES;
    const uint8_t flen = (uint8_t)(n - CTR_BYTES - Chaskey::TAG_BYTES);
    if (f[0] != proto::SYNC || f[1] > proto::MAX_PAYLOAD ||
        flen != proto::HEADER_BYTES + f[1] + proto::CRC_BYTES)
        return;
    const uint8_t covered = (uint8_t)(proto::HEADER_BYTES - 1 + f[1]);
    const uint16_t crc = crc16(f + 1, covered);
    if ((uint8_t)crc != f[1 + covered] || (uint8_t)(crc >> 8) != f[2 + covered]) return;
    memcpy(cmd_, f, flen);
    if (ctr > mark_) {  // past the mark: a new one in the EEPROM first
        want_mark_ = ctr > 0xFFFFFFFFu - COUNTER_BLOCK ? 0xFFFFFFFFu : ctr + COUNTER_BLOCK;
        mark_buf_[0] = (uint8_t)want_mark_;
        mark_buf_[1] = (uint8_t)(want_mark_ >> 8);
        mark_buf_[2] = (uint8_t)(want_mark_ >> 16);
        mark_buf_[3] = (uint8_t)(want_mark_ >> 24);
        const uint16_t crc = crc16(mark_buf_, 4);
        mark_buf_[4] = (uint8_t)crc;
        mark_buf_[5] = (uint8_t)(crc >> 8);
        // a full queue (a forget under way): the datagram is dropped, as lost
        if (!queue((uint16_t)(COUNTER_AT + mark_rec_ * COUNTER_RECORD), COUNTER_RECORD, mark_buf_, 1)) return;
        cmd_held_ = true;
        return;
    }
    cmd_ready_ = true;
}

bool Wifi::command(uint8_t& type, uint8_t& seq, const uint8_t*& payload, uint8_t& len) {
    if (!cmd_ready_) return false;
    cmd_ready_ = false;
    type = cmd_[2];
    seq = cmd_[3];
    len = cmd_[1];
    payload = cmd_ + proto::HEADER_BYTES;
    return true;
}

void Wifi::next_action(Board& b, uint32_t now) {
    switch (step_) {
    case S_RESET:
        if (now - t_ < RESET_LOW_US) return;
        b.pin_write(nina::RESETN_PIN, true);
        step_ = S_BOOT;
        t_ = now;
        return;
    case S_BOOT:
        if (now - t_ < BOOT_US) return;
        b.pin_write(nina::GPIO0_PIN, false);
        b.pin_input(nina::GPIO0_PIN);  // from now on the module's "data waiting"
        link_.begin(nina::SET_PASSPHRASE, 2);
        link_.param(ssid_, ssid_len_);
        link_.param(pass_, pass_len_);
        link_.start(now);
        step_ = S_JOIN;
        state_ = JOINING;
        t_ = now;
        return;
    case S_STATUS:
        if (now - last_check_ < STATUS_PERIOD_US) return;
        last_check_ = now;
        link_.begin(nina::GET_CONN_STATUS, 0);
        link_.start(now);
        return;
    case S_WAIT_REJOIN:
        if (now - t_ >= REJOIN_US) restart(b, now);
        return;
    case S_IDLE:
        break;
    default:
        return;
    }
    // Up: what data is waiting first (not while a command waits for its
    // counter mark: the module keeps the datagrams), then the batch, then
    // the status.
    if (!cmd_held_ && b.pin_read(nina::GPIO0_PIN)) {
        step_ = S_AVAIL;
        cmd_socket(nina::AVAIL_DATA_TCP, now);
    } else if (ident_len_ && now - last_announce_ >= ANNOUNCE_US && now - last_send_ >= SEND_PERIOD_US) {
        last_announce_ = now;
        start_packet(1, now);
    } else if (committed_ > 0 && host_known_ && now - last_send_ >= SEND_PERIOD_US) {
        start_packet(0, now);
    } else if (now - last_check_ >= CHECK_PERIOD_US) {
        last_check_ = now;
        link_.begin(nina::GET_CONN_STATUS, 0);
        link_.start(now);
        step_ = S_CHECK;
    } else if (!host_known_ && committed_ > 0) {
        len_ = committed_ = 0;  // nobody to send to: keep only fresh frames
        frame_left_ = 0;
    }
}

void Wifi::on_reply(Board& b, uint32_t now) {
    const bool ok = link_.ok();
    switch (step_) {
    case S_JOIN:
        step_ = S_STATUS;
        last_check_ = now;
        return;
    case S_STATUS:
        if (ok && reply_byte() == nina::WL_CONNECTED) {
            link_.begin(nina::SET_POWER_MODE, 1);
            const uint8_t off = 0;  // noLowPowerMode
            link_.param(&off, 1);
            link_.start(now);
            step_ = S_POWER;
        } else if (now - t_ > JOIN_TIMEOUT_US) {
            restart(b, now);
        }
        return;
    case S_POWER:
        link_.begin(nina::GET_SOCKET, 0);
        link_.start(now);
        step_ = S_SOCKET;
        return;
    case S_SOCKET: {
        sock_ = reply_byte();
        link_.begin(nina::START_SERVER_TCP, 3);
        const uint8_t port[2] = {(uint8_t)(PORT >> 8), (uint8_t)(PORT & 0xFF)};
        link_.param(port, 2);
        link_.param(&sock_, 1);
        const uint8_t udp = 1;
        link_.param(&udp, 1);
        link_.start(now);
        step_ = S_BIND;
        return;
    }
    case S_BIND:
        if (ok && reply_byte() == 1) {
            // Up once the signal is known: an identify or wifi frame never
            // says "up, 0 dBm" (S_RSSI sets UP).
            last_check_ = now;
            link_.begin(nina::GET_CURR_RSSI, 0);
            link_.start(now);
            step_ = S_RSSI;
        } else {
            restart(b, now);
        }
        return;
    case S_BEGIN_PACKET:
    case S_INSERT: {
        if (sent_pos_ >= sending_ && hdr_sent_) {
            cmd_socket(nina::SEND_DATA_UDP, now);
            step_ = S_SEND;
            return;
        }
        // The header rides in the first piece.
        const uint8_t room = hdr_sent_ ? CHUNK : (uint8_t)(CHUNK - HDR_BYTES);
        const uint16_t left = (uint16_t)(sending_ - sent_pos_);
        const uint8_t n = left > room ? room : (uint8_t)left;
        link_.begin(nina::INSERT_DATABUF, 2);
        link_.param16(&sock_, 1);
        if (!hdr_sent_) {
            link_.param16(hdr_, HDR_BYTES);
            hdr_sent_ = true;
        } else {
            link_.param16(hdr_, 0);  // its length bytes; the data follows
        }
        // A batch's bytes go from batch_ itself (link_.tail: a 128-byte copy
        // into the command was ~1,000 cycles on the 4809, 8 a byte). They
        // stay put until SEND_DATA_UDP's reply (tee() appends past them) and
        // are spent by the transfer, so a send that does not finish drops
        // them (drop_sent). The announce's identify frame is copied: tee()
        // may replace ident_, and it goes again a second later.
        if (kind_) {
            link_.append(ident_ + sent_pos_, n);
        } else {
            link_.tail(batch_ + sent_pos_, n);
        }
        link_.start(now);
        sent_pos_ = (uint16_t)(sent_pos_ + n);
        step_ = S_INSERT;
        return;
    }
    case S_SEND:
        if (ok && reply_byte() == 1) ++sent_;
        step_ = S_IDLE;
        if (kind_) return;
        drop_sent();
        return;
    case S_AVAIL:
        avail_ = link_.reply_len() >= 4 ? (uint16_t)(link_.reply()[2] | (link_.reply()[3] << 8)) : 0;
        if (!ok || avail_ == 0) {
            step_ = S_IDLE;
            return;
        }
        cmd_socket(nina::GET_REMOTE_DATA, now);
        step_ = S_REMOTE;
        return;
    case S_REMOTE: {
        const uint8_t* r = link_.reply();
        if (ok && link_.reply_len() >= 9 && r[1] == 4 && r[6] == 2) {
            memcpy(from_ip_, r + 2, 4);
            memcpy(from_port_, r + 7, 2);
        }
        link_.begin(nina::GET_DATABUF_TCP, 2);
        link_.param16(&sock_, 1);
        const uint8_t want[2] = {nina::REPLY_MAX - 8, 0};  // little-endian, as nina-fw reads it
        link_.param16(want, 2);
        link_.start(now);
        step_ = S_READ;
        return;
    }
    case S_READ:
        step_ = S_IDLE;
        if (ok && link_.reply_len() >= 3) {
            // Checked in the next pass: the tag costs ~3,600 cycles, the
            // read that brought it ~2,700; one pass takes one of them.
            const uint16_t n = (uint16_t)((link_.reply()[1] << 8) | link_.reply()[2]);
            const uint16_t have = (uint16_t)(link_.reply_len() - 3);
            verify_len_ = (uint8_t)(n < have ? n : have);
            step_ = S_VERIFY;
        }
        return;
    case S_CHECK:
        if (!ok || reply_byte() != nina::WL_CONNECTED) {
            state_ = LOST;
            step_ = S_WAIT_REJOIN;
            t_ = now;
            return;
        }
        link_.begin(nina::GET_CURR_RSSI, 0);
        link_.start(now);
        step_ = S_RSSI;
        return;
    case S_RSSI:
        if (ok && link_.reply_len() >= 3) rssi_ = (int8_t)link_.reply()[2];
        state_ = UP;
        step_ = S_IDLE;
        return;
    default:
        return;
    }
}

uint8_t Wifi::report(uint8_t* p) const {
    if (state_ == reported_state_ && rssi_ == reported_rssi_ && now_ - last_report_ < REPORT_US) return 0;
    proto::Wifi m;
    m.state = state_;
    m.rssi_dbm = state_ == UP ? rssi_ : 0;
    m.refused_tag = refused_tag_;
    m.refused_replay = refused_replay_;
    m.module_resets = resets_;
    return proto::encode(m, p);
}

void Wifi::poll(Board& b, bool eeprom_free) {
    const uint32_t now = b.micros();
    now_ = now;
    if (njobs_) persist_step(b, eeprom_free);
    if (rejoin_ && !link_.busy()) {  // a new network: the module joins it afresh
        rejoin_ = false;
        restart(b, now);
    }
    if (step_ == S_VERIFY) {  // the link is idle: its reply still holds the datagram
        datagram(link_.reply() + 3, verify_len_, now);
        step_ = S_IDLE;
        return;
    }
    if (link_.busy()) {
        if (link_.poll(b, now)) {
            on_reply(b, now);
        } else if (link_.busy() && link_.waited(now) > REPLY_TIMEOUT_US) {
            ++resets_;  // the ready line never came: reset the module
            if (kind_ == 0) drop_sent();  // the transfers spent those bytes
            sending_ = 0;
            restart(b, now);
        }
        return;
    }
    next_action(b, now);
}

}  // namespace w2r
