// LSM6DS3 / LSM6DS3TR-C over SPI: identity check, configuration from the
// spec (w2r::cfg::IMU_CTRL*), and data-ready polling of the status register.
// Polling rather than the INT1 line keeps the board layer to SPI alone; one
// poll is two bytes on the bus.
#ifndef W2R_LSM6DS3_H
#define W2R_LSM6DS3_H

#include <stdint.h>

#include "w2r_board.h"

namespace w2r {

// Raw sample as the chip lays it out from OUTX_L_G: gyro x y z, accel x y z.
struct ImuRaw {
    int16_t gyro[3];
    int16_t accel[3];
};

class Lsm6ds3 {
public:
    // Register map (datasheet). Register *values* come from w2r::cfg.
    static const uint8_t REG_WHO_AM_I = 0x0F;
    static const uint8_t REG_CTRL1_XL = 0x10;
    static const uint8_t REG_CTRL2_G = 0x11;
    static const uint8_t REG_CTRL3_C = 0x12;
    static const uint8_t REG_STATUS = 0x1E;
    static const uint8_t REG_OUTX_L_G = 0x22;
    static const uint8_t STATUS_XLDA = 0x01;
    static const uint8_t STATUS_GDA = 0x02;

    Lsm6ds3() : id_(0), present_(false) {}

    // Identify and configure; false when the chip is absent or does not
    // keep its configuration (a floating bus reads 0xFF, a shorted 0x00).
    bool begin(Board& b);

    // True when a new accel+gyro pair was latched and has been read.
    bool poll(Board& b, ImuRaw& out);

    uint8_t id() const { return id_; }
    bool present() const { return present_; }

    static bool id_ok(uint8_t id);

private:
    uint8_t read_reg(Board& b, uint8_t reg);
    void write_reg(Board& b, uint8_t reg, uint8_t v);

    uint8_t id_;
    bool present_;
};

}  // namespace w2r

#endif
