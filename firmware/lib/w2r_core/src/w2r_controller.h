// The controller: owns every core module and runs them from loop().
// firmware/src/main.cpp creates one with its Board and calls
//   setup()                 once, after the board's pins, SPI and serial link are up
//   loop()                  as often as possible (it never waits)
//   encoder_init(leg, a, b) before attaching the encoder interrupts
//   encoder_edge(leg, a, b) from the encoder pin-change ISRs
//
// One loop() pass: take host bytes and act on commands; poll the IMU and,
// on a new sample, run the outer step (estimator + gait engine); run the
// inner step (two PIDs + motors + stall watch) when its tick is due; send
// telemetry when due and the transmit ring has room; drain queued frames.
// outer_step(), inner_step() and send_telemetry() are public so the cycle
// benchmark and tests can time and drive them one at a time.
#ifndef W2R_CONTROLLER_H
#define W2R_CONTROLLER_H

#include <stddef.h>
#include <stdint.h>

#include "w2r_board.h"
#include "w2r_estimator.h"
#include "w2r_frame.h"
#include "w2r_gait_engine.h"
#include "w2r_homing.h"
#include "w2r_lsm6ds3.h"
#include "w2r_motor.h"
#include "w2r_params.h"
#include "w2r_pid.h"
#include "w2r_quadrature.h"
#include "w2r_safety.h"
#include "w2r_scheduler.h"
#include "w2r_wifi_config.h"
#ifndef W2R_NO_FIELD
#include "w2r_store.h"
#endif

// W2R_NO_FIELD: a build without bring-up pulses, jog and the EEPROM
// parameter store (~4.5 KB of flash, 160 B of RAM), for a board with no
// room left; no build sets it today (firmware/avr/Makefile has the figures).

namespace w2r {

class Controller {
public:
    // Watchdog resets in a row after which start-up leaves the IMU alone and
    // stays stopped with it marked failed (FAULT_IMU_ABSENT). The bus to the
    // IMU is where a pass can hang for good (an SPI transfer that never
    // completes, issue 27: 79 resets in 8 s, each start-up hanging again
    // with the driver enabled between them). One reset may be a glitch (a
    // spike, a marginal supply); the same hang three times running is the
    // hardware. Our choice.
    static const uint8_t WATCHDOG_GIVE_UP = 3;

    explicit Controller(Board& b);
    // Placement construction (main.cpp's setup() brings the controller to its
    // power-up state): class-scoped, so no core's <new> is needed.
    static void* operator new(size_t, void* where) { return where; }

    void setup();
    void loop();

    void encoder_init(uint8_t leg, bool a, bool b) { enc_[leg].init(a, b); }
    void encoder_edge(uint8_t leg, bool a, bool b) { enc_[leg].edge(a, b); }
    // 2x / 1x decoding: channel A's interrupt fired, these are the levels now.
    void encoder_a_edge(uint8_t leg, bool a, bool b) { enc_[leg].a_edge(a, b, cfg::ENC_DECODING[leg] == 1); }
    // 2x decoding, the sense already decided (A != B after A's edge).
    void encoder_a_step(uint8_t leg, bool forward) { enc_[leg].a_step(forward); }
    volatile uint16_t* encoder_raw(uint8_t leg) { return enc_[leg].raw_address(); }

    // Pieces of loop(), for the benchmark and tests.
    void outer_step(uint32_t now_us, const ImuRaw& raw);
    void inner_step(uint32_t now_us);
    bool send_telemetry();
    void pump_tx() { tx_.pump(b_); }
    bool tx_idle() const { return tx_.idle(); }
    void handle_command(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len);
    // The identify frame, unasked (boot, a WiFi watcher without the key):
    // false when the queue was full. Not a sign of life for the watchdog.
    bool send_identify();
    // The WiFi link (main.cpp, boards with the NINA module): its state and
    // RSSI for identify, and its own frames into the serial stream (in
    // sequence, teed to WiFi as every frame is). False: the queue was full.
    // The network and key commands go to c (none: unknown_command).
    void set_wifi_config(WifiConfig* c) { wifi_cfg_ = c; }
    // A command that came over WiFi: as handle_command, but commands
    // flagged serial_only are refused.
    void handle_wifi_command(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len) {
        via_wifi_ = true;
        handle_command(type, seq, payload, len);
        via_wifi_ = false;
    }
    void wifi_link(uint8_t state, int8_t rssi) {
        wifi_state_ = state;
        wifi_rssi_ = rssi;
    }
    bool send_frame(uint8_t type, const uint8_t* payload, uint8_t len) { return tx_.enqueue(type, payload, len); }
#ifndef W2R_NO_FIELD
    // No save of the parameters has bytes in the EEPROM's page buffer.
    bool eeprom_idle() const { return !store_.busy(); }
#else
    bool eeprom_idle() const { return true; }
#endif

    // Read-outs (tests, benchmark).
    uint8_t fault() const { return safety_.fault(); }
    uint8_t req_mode() const { return req_mode_; }
    uint8_t homed() const { return homing_.status(); }
    // The mode program (modes.program): whether it still runs, and the
    // index of the next change it waits for.
    bool program_running() const { return program_ == PROGRAM_RUNNING; }
    uint8_t program_index() const { return program_step_; }
    const GaitEngine& gait() const { return gait_; }
    const Estimator& estimator() const { return est_; }
    int16_t duty(uint8_t leg) const { return motor_[leg].duty(); }
    uint16_t rx_errors() const;
    uint16_t dropped() const { return tx_.dropped(); }
    uint32_t now_ms() const { return clock_.ms(); }
    void fill_telemetry(proto::Telemetry& m);

private:
    enum ProgramStatus { PROGRAM_WAITING = 0, PROGRAM_RUNNING = 1, PROGRAM_ENDED = 2 };
    inline __attribute__((always_inline)) void read_counts();
    void program_begin(uint32_t now_ms);
    void program_step(uint32_t now_ms);
    void check_link(uint32_t now_us);
    void trip(uint8_t fault, uint32_t now_us);
    void start_homing(uint32_t now_us);
    void homing_step(uint32_t now_us);
    inline void leg_step(uint8_t i, uint32_t now_us) __attribute__((always_inline));
    void apply_param(uint8_t id);
    uint8_t clear_fault(uint32_t now_us);
    void send_event();
    void ack(uint8_t type, uint8_t seq, uint8_t status);
    void send_param(uint8_t id, uint8_t status);
    void service_rx();
    void count_rx_error();
#ifndef W2R_NO_FIELD
    void apply_all_params();
    // w2r_field.cpp: the field commands (jog, bring-up pulses, saved
    // parameters), their dispatch table, the bench state and the store.
    void field_command(uint8_t type, uint8_t seq, const uint8_t* payload, uint8_t len);
    uint8_t field_jog(const uint8_t* payload, uint8_t len);
    uint8_t field_pulse(const uint8_t* payload, uint8_t len);
    uint8_t field_save(const uint8_t* payload, uint8_t len);
    uint8_t field_reset(const uint8_t* payload, uint8_t len);
    uint8_t wifi_stage(const uint8_t* payload, uint8_t len);
    uint8_t wifi_join(const uint8_t* payload, uint8_t len);
    uint8_t wifi_key(const uint8_t* payload, uint8_t len);
    uint8_t wifi_forget(const uint8_t* payload, uint8_t len);
    bool stopped() const;
    void field_setup();
    void field_loop();
    void bench_step(uint32_t now_us);
    void leave_bench(uint32_t now_us);

    ParamStore store_;
    uint8_t param_source_;   // proto::ParamSource, for identify
    bool bench_;             // bring-up: PIDs off, the legs move only by pulses
    int8_t pulse_leg_;       // -1: no pulse running
    int16_t pulse_duty_;
    uint32_t pulse_start_us_, pulse_us_, pulse_still_us_;
    int32_t pulse_ref_;
    bool pulse_ranged_;      // the range's ends stop this pulse (w2r_field.cpp)
#endif

    Board& b_;
    Lsm6ds3 imu_;
    Estimator est_;
    Quadrature enc_[cfg::LEG_COUNT];
    Pid pid_[cfg::LEG_COUNT];
    Motor motor_[cfg::LEG_COUNT];
    GaitEngine gait_;
    Homing homing_;
    Safety safety_;
    Params params_;
    FrameParser rx_;
    TxLink tx_;
    Periodic inner_;
    Periodic telem_;
    LoopStats stats_;
    MsClock clock_;

    ImuRaw raw_;
    int32_t counts_[cfg::LEG_COUNT];
    uint32_t last_sample_us_;  // the last IMU sample (or, before the first, the end of the IMU's start-up)
    bool imu_seen_;            // a sample came since start-up / clear-fault: the time-out is armed
    uint32_t last_rx_us_;  // when the last host byte came (partial-frame time-out)
    uint16_t rx_errors_;
    uint8_t req_mode_;
    uint8_t resume_mode_;  // mode to request once start-up homing ends
    uint32_t last_host_us_;  // when the last complete host frame came (link watchdog)
    bool host_seen_;         // a host has spoken since reset: the link watchdog is armed
    uint8_t wifi_state_;     // proto::WifiState, for identify
    int8_t wifi_rssi_;
    WifiConfig* wifi_cfg_;
    bool via_wifi_;          // the command being handled came over WiFi
    uint8_t program_;        // ProgramStatus
    uint8_t program_step_;   // next entry of gait::PROGRAM
    uint32_t mode_ms_;       // when the program's current mode was requested (t_mode)
    bool telem_pending_;
};

}  // namespace w2r

#endif
