// SPI shim: the megaAVR SPI library's interface, routed to the LSM6DS3
// model while the IMU chip-select pin is LOW.
#ifndef W2R_HIL_SPI_H
#define W2R_HIL_SPI_H

#include "Arduino.h"

#define LSBFIRST 0
#define MSBFIRST 1
#define SPI_MODE0 0x00
#define SPI_MODE1 0x04
#define SPI_MODE2 0x08
#define SPI_MODE3 0x0C

class SPISettings {
public:
    SPISettings() : clock(4000000UL), bitOrder(MSBFIRST), dataMode(SPI_MODE0) {}
    SPISettings(uint32_t clock_hz, uint8_t bit_order, uint8_t data_mode)
        : clock(clock_hz), bitOrder(bit_order), dataMode(data_mode) {}
    uint32_t clock;
    uint8_t bitOrder;
    uint8_t dataMode;
};

class SPIClass {
public:
    void begin();
    void end();
    void beginTransaction(SPISettings settings);
    void endTransaction();
    uint8_t transfer(uint8_t data);
    uint16_t transfer16(uint16_t data);
    void transfer(void* buf, size_t count);
};

extern SPIClass SPI;

#endif
