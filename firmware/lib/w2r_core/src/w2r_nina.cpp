#include "w2r_nina.h"

#include <string.h>

namespace w2r {
namespace nina {

namespace {
const uint8_t START = 0xE0, END = 0xEE, ERR = 0xEF, REPLY = 0x80;
// Bytes clocked before the reply's START shows (spi_drv.cpp allows 1000;
// nina-fw's reply buffer starts with it).
const uint8_t START_SCAN = 8;
}  // namespace

void Link::begin(uint8_t cmd, uint8_t nparams) {
    cmd_[0] = START;
    cmd_[1] = cmd;
    cmd_id_ = cmd;
    cmd_[2] = nparams;
    cmd_len_ = 3;
    tail_n_ = 0;
}

void Link::param(const uint8_t* p, uint8_t n) {
    if (cmd_len_ + 1 + n > CMD_MAX - 1) return;
    cmd_[cmd_len_++] = n;
    memcpy(cmd_ + cmd_len_, p, n);
    cmd_len_ = (uint8_t)(cmd_len_ + n);
}

void Link::param16(const uint8_t* p, uint8_t n) {
    if (cmd_len_ + 2 + n > CMD_MAX - 1) return;
    cmd_[cmd_len_++] = 0;
    last_len_ = cmd_len_;
    cmd_[cmd_len_++] = n;
    memcpy(cmd_ + cmd_len_, p, n);
    cmd_len_ = (uint8_t)(cmd_len_ + n);
}

void Link::append(const uint8_t* p, uint8_t n) {
    if (cmd_len_ + n > CMD_MAX - 1) return;
    memcpy(cmd_ + cmd_len_, p, n);
    cmd_len_ = (uint8_t)(cmd_len_ + n);
    cmd_[last_len_] = (uint8_t)(cmd_[last_len_] + n);
}

void Link::tail(uint8_t* p, uint8_t n) {
    tail_ = p;
    tail_n_ = n;
    cmd_[last_len_] = (uint8_t)(cmd_[last_len_] + n);
}

void Link::start(uint32_t now_us) {
    if (tail_n_ == 0) cmd_[cmd_len_++] = END;  // else after the tail (poll())
    phase_ = SEND;
    since_us_ = now_us;
    ok_ = false;
}

void Link::read_reply(Board& b) {
    rep_len_ = 0;
    uint8_t c = 0;
    for (uint8_t i = 0; i < START_SCAN && c != START && c != ERR; ++i) c = b.spi_transfer(0xFF);
    if (c != START) return;
    if (b.spi_transfer(0xFF) != (uint8_t)(cmd_id_ | REPLY)) return;
    const uint8_t n = b.spi_transfer(0xFF);
    rep_[rep_len_++] = n;
    const bool data16 = cmd_id_ == GET_DATABUF_TCP;
    for (uint8_t k = 0; k < n; ++k) {
        uint16_t len;
        if (data16) {
            const uint8_t hi = b.spi_transfer(0xFF);
            const uint8_t lo = b.spi_transfer(0xFF);
            len = (uint16_t)((hi << 8) | lo);
            if (rep_len_ + 2 <= REPLY_MAX) {
                rep_[rep_len_++] = hi;
                rep_[rep_len_++] = lo;
            }
        } else {
            len = b.spi_transfer(0xFF);
            if (rep_len_ < REPLY_MAX) rep_[rep_len_++] = (uint8_t)len;
        }
        if (len > REPLY_MAX) return;  // more than we asked for: not a reply of ours
        for (uint16_t i = 0; i < len; ++i) {
            const uint8_t v = b.spi_transfer(0xFF);
            if (rep_len_ < REPLY_MAX) rep_[rep_len_++] = v;
        }
    }
    ok_ = b.spi_transfer(0xFF) == END;
}

bool Link::poll(Board& b, uint32_t now_us) {
    if (phase_ == IDLE || b.pin_read(ACK_PIN)) return false;  // HIGH: nothing queued yet
    b.spi_select(CS_PIN);
    if (phase_ == SEND) {
        b.spi_exchange(cmd_, cmd_len_);  // the command is spent: its bytes come back over it
        if (tail_n_) {
            b.spi_exchange(tail_, tail_n_);
            end_ = END;
            b.spi_exchange(&end_, 1);
        }
        b.spi_deselect(CS_PIN);
        phase_ = AWAIT;
        since_us_ = now_us;
        return false;
    }
    read_reply(b);
    b.spi_deselect(CS_PIN);
    phase_ = IDLE;
    return true;
}

}  // namespace nina
}  // namespace w2r
