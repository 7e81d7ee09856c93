// avr/io.h shim: the subset of the ATmega4809 peripheral registers that the
// firmware writes or reads directly on the megaAVR build (datasheet
// DS40002173; names and bit values as the device header spells them). The
// firmware accesses them as plain memory, so a write costs no shim call; the
// models read them where their behaviour depends on them:
//   SPI0      hil_spi.cpp    control registers decide whether a transfer
//                            reaches the LSM6DS3 (mode, bit order, clock) or
//                            never completes (SPI disabled)
//   WDT       hil_avr.cpp    period -> the watchdog model resets the firmware
//   RSTCTRL   hil_avr.cpp    RSTFR holds the cause of the last reset
//   PORTx / VPORTx           pin-change flags and input levels of the ports
//                            that carry pins with a port ISR (hil_avr.cpp)
//   USART3                   the serial link (hil_usart.cpp): CTRLA / CTRLB
//                            writes, TXDATAL writes and RXDATAL reads reach
//                            the model, which raises the DRE / RXC vectors
//   PORTMUX, SIGROW          plain memory (route; oscillator error 0)
#ifndef W2R_HIL_AVR_IO_H
#define W2R_HIL_AVR_IO_H

#include <stdint.h>

// A write-1-to-clear flag register (PORTx/VPORTx.INTFLAGS, RSTCTRL.RSTFR):
// reads give the flags, a write records the 1s as "clear these", which the
// model applies (hil_avr.cpp). Plain memory could not tell a handler that
// cleared its flags from one that never touched them.
struct W2rHilFlags {
    uint8_t v;
    uint8_t written;
    operator uint8_t() const { return v; }
    W2rHilFlags& operator=(uint8_t w) {
        written = static_cast<uint8_t>(written | w);
        return *this;
    }
};

typedef struct {
    volatile uint8_t CTRLA, CTRLB, INTCTRL, INTFLAGS, DATA;
} SPI_t;

// USART registers whose access is an event for the model (hil_usart.cpp):
// a write to CTRLA may unmask a pending interrupt (the chip takes it after
// the instruction), a write to CTRLB enables the transmitter / receiver at
// the rate BAUD sets, TXDATAL hands the transmitter a byte, and reading
// RXDATAL takes the oldest received byte out of the two-level FIFO.
void w2r_hil_usart_ctrl_written(int reg);
void w2r_hil_usart_tx(uint8_t b);
uint8_t w2r_hil_usart_rx(void);
uint8_t w2r_hil_usart_status(void);
template <int REG>
struct W2rHilUsartCtrl {
    uint8_t v;
    operator uint8_t() const { return v; }
    W2rHilUsartCtrl& operator=(uint8_t w) {
        v = w;
        w2r_hil_usart_ctrl_written(REG);
        return *this;
    }
};
struct W2rHilUsartTx {
    operator uint8_t() const { return 0; }  // write-only on the chip
    W2rHilUsartTx& operator=(uint8_t b) {
        w2r_hil_usart_tx(b);
        return *this;
    }
};
struct W2rHilUsartRx {
    operator uint8_t() const { return w2r_hil_usart_rx(); }
};
struct W2rHilUsartStatus {
    uint8_t written;  // write-1-to-clear requests (TXCIF...): not modelled
    operator uint8_t() const { return w2r_hil_usart_status(); }
    W2rHilUsartStatus& operator=(uint8_t w) {
        written = w;
        return *this;
    }
};

typedef struct {
    W2rHilUsartRx RXDATAL;
    volatile uint8_t RXDATAH;
    W2rHilUsartTx TXDATAL;
    volatile uint8_t TXDATAH;
    W2rHilUsartStatus STATUS;
    W2rHilUsartCtrl<0> CTRLA;
    W2rHilUsartCtrl<1> CTRLB;
    volatile uint8_t CTRLC;
    volatile uint16_t BAUD;
} USART_t;

typedef struct {
    volatile uint8_t EVSYSROUTEA, CCLROUTEA, USARTROUTEA, TWISPIROUTEA, TCAROUTEA, TCBROUTEA;
} PORTMUX_t;

typedef struct {
    volatile uint8_t DEVICEID0, DEVICEID1, DEVICEID2, SERNUM[10];
    volatile uint8_t TEMPSENSE0, TEMPSENSE1, OSC16ERR3V, OSC16ERR5V, OSC20ERR3V, OSC20ERR5V;
} SIGROW_t;

typedef struct {
    volatile uint8_t CTRLA, STATUS;
} WDT_t;

typedef struct {
    W2rHilFlags RSTFR;
    volatile uint8_t SWRR;
} RSTCTRL_t;

typedef struct {
    volatile uint8_t DIR, DIRSET, DIRCLR, DIRTGL, OUT, OUTSET, OUTCLR, OUTTGL, IN;
    W2rHilFlags INTFLAGS;
    volatile uint8_t PORTCTRL;
    volatile uint8_t reserved_[5];
    volatile uint8_t PIN0CTRL, PIN1CTRL, PIN2CTRL, PIN3CTRL, PIN4CTRL, PIN5CTRL, PIN6CTRL, PIN7CTRL;
} PORT_t;

typedef struct {
    volatile uint8_t DIR, OUT, IN;
    W2rHilFlags INTFLAGS;
} VPORT_t;

#define W2R_HIL_PORTS 6  // A..F

extern SPI_t w2r_hil_spi0;
extern WDT_t w2r_hil_wdt;
extern RSTCTRL_t w2r_hil_rstctrl;
extern PORT_t w2r_hil_port[W2R_HIL_PORTS];
extern VPORT_t w2r_hil_vport[W2R_HIL_PORTS];
extern USART_t w2r_hil_usart3;
extern PORTMUX_t w2r_hil_portmux;
extern SIGROW_t w2r_hil_sigrow;

#define SPI0 (w2r_hil_spi0)
#define WDT (w2r_hil_wdt)
#define RSTCTRL (w2r_hil_rstctrl)
#define PORTA (w2r_hil_port[0])
#define PORTB (w2r_hil_port[1])
#define PORTC (w2r_hil_port[2])
#define PORTD (w2r_hil_port[3])
#define PORTE (w2r_hil_port[4])
#define PORTF (w2r_hil_port[5])
#define VPORTA (w2r_hil_vport[0])
#define VPORTB (w2r_hil_vport[1])
#define VPORTC (w2r_hil_vport[2])
#define VPORTD (w2r_hil_vport[3])
#define VPORTE (w2r_hil_vport[4])
#define VPORTF (w2r_hil_vport[5])
#define USART3 (w2r_hil_usart3)
#define PORTMUX (w2r_hil_portmux)
#define SIGROW (w2r_hil_sigrow)

#define PIN0_bm 0x01
#define PIN1_bm 0x02
#define PIN2_bm 0x04
#define PIN3_bm 0x08
#define PIN4_bm 0x10
#define PIN5_bm 0x20
#define PIN6_bm 0x40
#define PIN7_bm 0x80

// USARTn.CTRLA / CTRLB / CTRLC / STATUS
#define USART_RXCIE_bm 0x80
#define USART_TXCIE_bm 0x40
#define USART_DREIE_bm 0x20
#define USART_RXEN_bm 0x80
#define USART_TXEN_bm 0x40
#define USART_RXMODE_gm 0x06
#define USART_RXMODE_NORMAL_gc (0x00 << 1)
#define USART_RXMODE_CLK2X_gc (0x01 << 1)
#define USART_CMODE_ASYNCHRONOUS_gc (0x00 << 6)
#define USART_PMODE_DISABLED_gc (0x00 << 4)
#define USART_SBMODE_1BIT_gc (0x00 << 3)
#define USART_CHSIZE_8BIT_gc 0x03
#define USART_RXCIF_bm 0x80
#define USART_TXCIF_bm 0x40
#define USART_DREIF_bm 0x20

// PORTMUX.USARTROUTEA: USART3 on bits 7:6
#define PORTMUX_USART3_gm 0xC0
#define PORTMUX_USART3_DEFAULT_gc (0x00 << 6)
#define PORTMUX_USART3_ALT1_gc (0x01 << 6)

// SPI0.CTRLA / CTRLB
#define SPI_DORD_bm 0x40
#define SPI_MASTER_bm 0x20
#define SPI_CLK2X_bm 0x10
#define SPI_PRESC_gm 0x06
#define SPI_PRESC_gp 1
#define SPI_PRESC_DIV4_gc (0x00 << 1)
#define SPI_PRESC_DIV16_gc (0x01 << 1)
#define SPI_PRESC_DIV64_gc (0x02 << 1)
#define SPI_PRESC_DIV128_gc (0x03 << 1)
#define SPI_ENABLE_bm 0x01
#define SPI_BUFEN_bm 0x80
#define SPI_BUFWR_bm 0x40
#define SPI_SSD_bm 0x04
#define SPI_MODE_gm 0x03
#define SPI_MODE_0_gc 0x00
#define SPI_MODE_1_gc 0x01
#define SPI_MODE_2_gc 0x02
#define SPI_MODE_3_gc 0x03

// WDT.CTRLA: PERIOD in bits 3:0, cycles of the 1.024 kHz ULP clock
#define WDT_PERIOD_gm 0x0F
#define WDT_PERIOD_OFF_gc 0x00
#define WDT_PERIOD_8CLK_gc 0x01
#define WDT_PERIOD_16CLK_gc 0x02
#define WDT_PERIOD_32CLK_gc 0x03
#define WDT_PERIOD_64CLK_gc 0x04
#define WDT_PERIOD_128CLK_gc 0x05
#define WDT_PERIOD_256CLK_gc 0x06

// RSTCTRL.RSTFR
#define RSTCTRL_PORF_bm 0x01
#define RSTCTRL_BORF_bm 0x02
#define RSTCTRL_EXTRF_bm 0x04
#define RSTCTRL_WDRF_bm 0x08
#define RSTCTRL_SWRF_bm 0x10
#define RSTCTRL_UPDIRF_bm 0x20

// PORTx.PINnCTRL: input sense configuration
#define PORT_ISC_gm 0x07
#define PORT_ISC_INTDISABLE_gc 0x00
#define PORT_ISC_BOTHEDGES_gc 0x01
#define PORT_ISC_RISING_gc 0x02
#define PORT_ISC_FALLING_gc 0x03
#define PORT_PULLUPEN_bm 0x08

// Configuration Change Protection: on the chip a timed unlock sequence;
// here the write itself.
#define _PROTECTED_WRITE(reg, value) ((reg) = (value))

// Port interrupt vectors: a firmware's ISR(PORTx_PORT_vect) defines the C
// function of that name; the port model calls it (hil_avr.cpp).
#define PORTA_PORT_vect w2r_hil_porta_vect
#define PORTB_PORT_vect w2r_hil_portb_vect
#define PORTC_PORT_vect w2r_hil_portc_vect
#define PORTD_PORT_vect w2r_hil_portd_vect
#define PORTE_PORT_vect w2r_hil_porte_vect
#define PORTF_PORT_vect w2r_hil_portf_vect
// USART3's data-register-empty and receive-complete vectors (hil_usart.cpp).
#define USART3_DRE_vect w2r_hil_usart3_dre_vect
#define USART3_RXC_vect w2r_hil_usart3_rxc_vect

#endif
