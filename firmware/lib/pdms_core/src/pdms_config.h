// The board's settings: channel table, calibration, limits, relays, failsafe and stream. Kept in
// the EEPROM behind a magic, a layout version, a length and a CRC; anything else falls back to the
// defaults.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "pdms_hal.h"
#include "pdms_safety.h"
#include "pdms_sampling.h"
#include "pdms_sensors.h"

namespace pdms {

struct ChannelSetup {
  SensorType sensor;
  Calibration calibration;
  CurrentLimit limit;
  char rail[kNameBytes];
};

struct NamedRelay {
  RelaySetup setup;
  char name[kNameBytes];
};

struct StreamSetup {
  uint16_t rate_hz;           // TELEMETRY frames per second; 0 = no stream
  uint8_t averaging_samples;  // conversions per channel averaged into one value
  uint8_t channel_mask;       // channels reported
};

const uint8_t kMaxAveragingSamples = 64;
const uint16_t kMinHeartbeatTimeoutMs = 50;
const uint16_t kMaxHeartbeatTimeoutMs = 60000;
const uint16_t kMaxThresholdMa = 32000;
const uint16_t kMinTripDurationMs = 1;
const uint16_t kMaxTripDurationMs = 60000;
const uint32_t kMinGainPpm = 1000;
const uint32_t kMaxGainPpm = 100000000;

// Names are NUL-padded, not NUL-terminated at full length (as on the wire).
struct BoardConfig {
  ChannelSetup channels[kChannelCount];
  NamedRelay relays[kRelayCount];
  StreamSetup stream;
  uint16_t heartbeat_timeout_ms;
};

// The Donkey robot of the pNav paper (host/pnav/profiles/donkey.toml).
void default_config(BoardConfig* config);

// Checks every field against its allowed range (the same checks the commands apply).
bool calibration_valid(SensorType sensor, const Calibration& calibration);
bool limit_valid(const CurrentLimit& limit);
bool config_valid(const BoardConfig& config);

// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), as the wire protocol uses.
uint16_t crc16_ccitt(const uint8_t* data, size_t length, uint16_t crc = 0xFFFF);

enum class LoadResult : uint8_t {
  kLoaded = 0,
  kBlank = 1,       // erased EEPROM (first boot): defaults
  kBadVersion = 2,  // written by another firmware layout: defaults
  kBadCrc = 3,      // corrupted: defaults
  kInvalid = 4,     // CRC fine but a value out of range: defaults
};

enum class SaveState : uint8_t { kIdle = 0, kWriting = 1, kDone = 2, kFailed = 3 };

// The image: magic (2), layout version (1), reserved (1), length (2), the BoardConfig, CRC (2).
// A save writes the body and CRC first and the header last, and only the bytes that differ.
class ConfigStore {
 public:
  static const uint16_t kAddress = 0;
  static const uint16_t kMagic = 0x5044;  // "PD"
  static const uint8_t kLayoutVersion = 1;

  explicit ConfigStore(NvStore& store)
      : store_(store), state_(SaveState::kIdle), next_(0), crc_(0) {}
  // Always leaves a usable configuration in *config.
  LoadResult load(BoardConfig* config);
  void begin_save(const BoardConfig& config);
  // Advances a save by at most one byte write; returns kWriting, then kDone or kFailed (read-back
  // mismatch) once, then kIdle.
  SaveState step();
  bool saving() const { return state_ == SaveState::kWriting; }
  // Blocking save for tools and tests: returns true when the image verified.
  bool save(const BoardConfig& config);
  static uint16_t stored_bytes() { return kImageHeaderBytes + sizeof(BoardConfig) + 2; }

 private:
  static const uint8_t kImageHeaderBytes = 6;
  static const uint8_t kComparesPerStep =
      16;  // bounds the time one step spends skipping equal bytes
  uint8_t image_byte(uint16_t offset) const;
  bool verify();
  NvStore& store_;
  BoardConfig snapshot_;
  SaveState state_;
  uint16_t next_;
  uint16_t crc_;
};

}  // namespace pdms
