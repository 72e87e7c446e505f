// The seam between the portable board logic and the hardware. The Arduino glue implements these on
// the ATmega2560; the native unit tests implement them in memory. No Arduino.h anywhere in this
// library.
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace pdms {

// Microseconds since boot; wraps after ~71 minutes, so callers compare with unsigned subtraction.
class Clock {
 public:
  virtual uint32_t now_us() = 0;

 protected:
  ~Clock() {}
};

// The eight relay outputs (Mega pins 22..29 = PORTA bits 0..7) written as electrical levels.
class DigitalOutputs {
 public:
  virtual void write_levels(uint8_t high_bits) = 0;

 protected:
  ~DigitalOutputs() {}
};

// The host link (UART0). Writes are all-or-nothing so a frame is never cut in half by a full queue.
class ByteStream {
 public:
  virtual int read_byte() = 0;  // -1 when nothing is waiting
  virtual size_t tx_free_bytes() = 0;
  virtual bool write_all(const uint8_t* data, size_t length) = 0;
  virtual uint16_t take_rx_overruns() = 0;  // hardware + ring overruns since the last call

 protected:
  ~ByteStream() {}
};

// Non-volatile store (the EEPROM). A byte write takes 3.4 ms on the chip, so writes are started one
// byte at a time and the main loop keeps running (sampling, trips, failsafe) while they complete.
class NvStore {
 public:
  virtual void read(uint16_t address, uint8_t* out, size_t length) = 0;
  virtual bool write_ready() = 0;
  virtual void start_write(uint16_t address, uint8_t value) = 0;

 protected:
  ~NvStore() {}
};

// What only the chip can do: reboot, report its free RAM.
class System {
 public:
  virtual void request_reboot() = 0;  // resets the chip after the transmit queue has drained
  virtual uint16_t free_ram_bytes() = 0;

 protected:
  ~System() {}
};

}  // namespace pdms
