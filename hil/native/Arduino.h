// Arduino API shim for the HIL: the subset the walk2roll firmware uses,
// with the names and signatures of the megaAVR core so firmware/src/main.cpp
// compiles unmodified on the host. Everything is backed by the virtual
// world in hil_clock.cpp: time only moves when the harness (or delay) moves it.
#ifndef W2R_HIL_ARDUINO_H
#define W2R_HIL_ARDUINO_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "avr/interrupt.h"
#include "avr/io.h"
#include "avr/pgmspace.h"

// The shim stands for the megaAVR core (ArduinoCore-megaavr 1.8.x), which
// the build system names with this macro; firmware code that works around
// that core's behaviour compiles here as it does for the robot.
#ifndef ARDUINO_ARCH_MEGAAVR
#define ARDUINO_ARCH_MEGAAVR 1
#endif
#ifndef F_CPU
#define F_CPU 16000000UL  // the UNO WiFi Rev2's clock
#endif

typedef uint8_t byte;
typedef bool boolean;
typedef uint8_t PinStatus;
typedef uint8_t PinMode;

// Values as in the megaAVR core (ArduinoCore-API).
#define LOW 0
#define HIGH 1
#define FALLING 2
#define RISING 3
#define CHANGE 4
#define INPUT 0
#define OUTPUT 1
#define INPUT_PULLUP 2

#define NOT_AN_INTERRUPT -1
// On the megaAVR every pin can interrupt and the number is the pin.
#define digitalPinToInterrupt(p) ((int)(p))

void pinMode(uint8_t pin, uint8_t mode);
void digitalWrite(uint8_t pin, uint8_t value);
int digitalRead(uint8_t pin);
void analogWrite(uint8_t pin, int value);

unsigned long micros(void);
unsigned long millis(void);
void delay(unsigned long ms);
void delayMicroseconds(unsigned int us);

void attachInterrupt(uint8_t interrupt, void (*isr)(void), int mode);
void detachInterrupt(uint8_t interrupt);
void noInterrupts(void);
void interrupts(void);

// Serial, for programs that use the core's (the self-test sketch; the
// firmware has its own USART driver on USART3's registers, avr/io.h and
// hil_usart.cpp). USART3 to the USB bridge on the UNO WiFi Rev2: a TX ring of 63
// bytes draining at baud/10 bytes per virtual second. Unlike the real core,
// write() never waits when the ring is full: the byte is dropped and
// counted.
class HardwareSerial {
public:
    void begin(unsigned long baud);
    void end();
    int available();
    int read();
    int peek();
    size_t write(uint8_t b);
    size_t write(const uint8_t* data, size_t n);
    int availableForWrite();
    void flush();
    // Text output, in case a debug path prints; binary firmware needn't.
    size_t print(const char* s);
    size_t print(long v);
    size_t println(const char* s);
    size_t println(long v);
    operator bool() { return true; }
};

extern HardwareSerial Serial;

#endif
