// Relays, overcurrent trips and the host-heartbeat failsafe: the parts that decide what is powered.
#pragma once

#include <stdint.h>

#include "pdms_sampling.h"
#include "pdms_sensors.h"

namespace pdms {

const uint8_t kRelayCount = 8;  // Mega pins 22..29 = PORTA bits 0..7
const uint8_t kFirstRelayPin = 22;

struct RelaySetup {
  bool active_low;  // most relay modules close on a low input
  bool boot_on;     // state from reset until the host says otherwise
  bool safe_on;     // state when the host is lost
};

// Logical relay states (bit set = powered) and the levels that produce them.
class RelayBank {
 public:
  RelayBank() : state_(0), active_low_(0), tripped_(0) {}
  void configure(const RelaySetup* setups);  // kRelayCount entries
  void boot();                               // every relay to its boot state, trips cleared
  // Sets the relays in mask to values; relays whose trip has latched stay open. Returns the state.
  uint8_t command(uint8_t mask, uint8_t values);
  void go_safe();
  void trip(uint8_t relay_mask);  // opens the relays and latches them open
  void clear_trips() { tripped_ = 0; }

  uint8_t state() const { return state_; }
  uint8_t tripped() const { return tripped_; }
  uint8_t levels() const { return static_cast<uint8_t>(state_ ^ active_low_); }
  uint8_t boot_mask() const { return boot_; }
  uint8_t safe_mask() const { return safe_; }
  uint8_t active_low_mask() const { return active_low_; }

 private:
  uint8_t state_;
  uint8_t active_low_;
  uint8_t boot_ = 0;
  uint8_t safe_ = 0;
  uint8_t tripped_;
};

struct CurrentLimit {
  uint16_t threshold_ma;    // |reading| above this trips; 0 disables the limit
  uint16_t duration_ms;     // for at least this long
  uint8_t trip_relay_mask;  // the relays that open
};

// Per-sample overcurrent detection: trips once every sample for the full duration read above the
// threshold. Compares ADC counts against a precomputed bound, so it costs a few cycles per sample.
class OvercurrentMonitor {
 public:
  OvercurrentMonitor();
  void configure(uint8_t channel, const CurrentLimit& limit, const ChannelConverter& converter);
  // Returns true on the sample that trips the channel (once, until clear()).
  bool on_sample(uint8_t channel, uint16_t raw_count, uint32_t now_us);
  void clear();
  uint8_t tripped_mask() const { return tripped_; }
  int32_t peak_milli(uint8_t channel) const { return peak_milli_[channel]; }

 private:
  int32_t zero_q4_[kChannelCount];
  int32_t bound_q4_[kChannelCount];  // 0 = disabled
  uint32_t duration_us_[kChannelCount];
  uint32_t above_since_us_[kChannelCount];
  int32_t peak_milli_[kChannelCount];
  int32_t scale_q8_[kChannelCount];
  uint8_t above_;
  uint8_t tripped_;
};

// The host link as the failsafe sees it.
enum class HostState : uint8_t {
  kNoHost = 0,     // since boot, no handshake yet: relays keep their boot states
  kConnected = 1,  // handshake done, heartbeats arriving
  kLost = 2,       // heartbeat timed out: relays are safe until a new handshake
};

class HostWatch {
 public:
  HostWatch() : state_(HostState::kNoHost), timeout_ms_(500), last_heard_us_(0) {}
  void set_timeout_ms(uint16_t timeout_ms) { timeout_ms_ = timeout_ms; }
  // Any valid frame from the host feeds the timer once connected.
  uint16_t timeout_ms() const { return timeout_ms_; }
  void on_handshake(uint32_t now_us);
  void on_host_frame(uint32_t now_us);  // ignored unless connected
  // True once, when the connected host has been silent for the timeout.
  bool check_lost(uint32_t now_us);
  HostState state() const { return state_; }
  bool connected() const { return state_ == HostState::kConnected; }

 private:
  HostState state_;
  uint16_t timeout_ms_;
  uint32_t last_heard_us_;
};

}  // namespace pdms
