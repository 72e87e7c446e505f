#include "pdms_config.h"

#include <string.h>

namespace pdms {

namespace {

void set_name(char* out, size_t capacity, const char* name) {
  memset(out, 0, capacity);
  size_t length = strlen(name);
  memcpy(out, name, length < capacity ? length : capacity);
}

void set_channel(BoardConfig* config, uint8_t index, SensorType type, const char* rail,
                 uint32_t gain_ppm) {
  ChannelSetup& channel = config->channels[index];
  channel.sensor = type;
  channel.calibration.zero_q4 = nominal_zero_q4(type);
  channel.calibration.gain_ppm = gain_ppm;
  channel.limit.threshold_ma = 0;
  channel.limit.duration_ms = 100;
  channel.limit.trip_relay_mask = 0;
  set_name(channel.rail, sizeof(channel.rail), rail);
}

void set_relay(BoardConfig* config, uint8_t index, const char* name, bool active_low, bool boot_on,
               bool safe_on) {
  NamedRelay& relay = config->relays[index];
  relay.setup.active_low = active_low;
  relay.setup.boot_on = boot_on;
  relay.setup.safe_on = safe_on;
  set_name(relay.name, sizeof(relay.name), name);
}

}  // namespace

void default_config(BoardConfig* config) {
  memset(config, 0, sizeof(*config));
  set_channel(config, 0, SensorType::kIna169, "motor_24v", kGainUnityPpm);
  set_channel(config, 1, SensorType::kAcs712_05b, "input_12v", kGainUnityPpm);
  set_channel(config, 2, SensorType::kAcs712_05b, "hub_5v", kGainUnityPpm);
  set_channel(config, 3, SensorType::kAcs712_05b, "compute_19v5", kGainUnityPpm);
  set_channel(config, 4, SensorType::kDivider, "motor_24v", 11 * kGainUnityPpm);
  set_channel(config, 5, SensorType::kDivider, "input_12v", 4 * kGainUnityPpm);
  set_channel(config, 6, SensorType::kDivider, "compute_19v5", 6 * kGainUnityPpm);
  set_channel(config, 7, SensorType::kDivider, "hub_5v", 2 * kGainUnityPpm);
  // The INA169 on the motor rail reads up to 5 A (5 V at 1 V/A): cut the motors at 4.5 A held 100
  // ms.
  config->channels[0].limit.threshold_ma = 4500;
  config->channels[0].limit.trip_relay_mask = 0x01;

  set_relay(config, 0, "motors", true, false, false);
  set_relay(config, 1, "lidar", true, true, true);
  set_relay(config, 2, "camera", true, true, true);
  set_relay(config, 3, "compute", true, true, true);
  for (uint8_t i = 4; i < kRelayCount; i++) set_relay(config, i, "", false, false, false);

  config->stream.rate_hz = 100;  // until the host asks for more
  config->stream.averaging_samples = 8;
  config->stream.channel_mask = 0xFF;
  config->heartbeat_timeout_ms = 500;
}

bool calibration_valid(SensorType sensor, const Calibration& calibration) {
  if (!sensor_type_valid(static_cast<uint8_t>(sensor))) return false;
  if (calibration.gain_ppm < kMinGainPpm || calibration.gain_ppm > kMaxGainPpm) return false;
  if (calibration.zero_q4 > kMaxZeroQ4) return false;
  return scale_q8(sensor, calibration.gain_ppm) != 0;
}

bool limit_valid(const CurrentLimit& limit) {
  return limit.threshold_ma <= kMaxThresholdMa && limit.duration_ms >= kMinTripDurationMs &&
         limit.duration_ms <= kMaxTripDurationMs;
}

bool config_valid(const BoardConfig& config) {
  for (uint8_t i = 0; i < kChannelCount; i++) {
    const ChannelSetup& channel = config.channels[i];
    if (!calibration_valid(channel.sensor, channel.calibration)) return false;
    if (!limit_valid(channel.limit)) return false;
  }
  if (config.stream.rate_hz > kMaxStreamRateHz) return false;
  if (config.stream.averaging_samples < 1 ||
      config.stream.averaging_samples > kMaxAveragingSamples) {
    return false;
  }
  return config.heartbeat_timeout_ms >= kMinHeartbeatTimeoutMs &&
         config.heartbeat_timeout_ms <= kMaxHeartbeatTimeoutMs;
}

uint16_t crc16_ccitt(const uint8_t* data, size_t length, uint16_t crc) {
  for (size_t i = 0; i < length; i++) crc = detail::crc16_update(crc, data[i]);
  return crc;
}

LoadResult ConfigStore::load(BoardConfig* config) {
  uint8_t header[kImageHeaderBytes];
  store_.read(kAddress, header, sizeof(header));
  uint16_t magic = static_cast<uint16_t>(header[0] | (header[1] << 8));
  uint16_t length = static_cast<uint16_t>(header[4] | (header[5] << 8));
  LoadResult result = LoadResult::kLoaded;
  if (magic == 0xFFFF && header[2] == 0xFF) {
    result = LoadResult::kBlank;
  } else if (magic != kMagic || header[2] != kLayoutVersion || length != sizeof(BoardConfig)) {
    result = LoadResult::kBadVersion;
  } else {
    store_.read(kAddress + kImageHeaderBytes, reinterpret_cast<uint8_t*>(config),
                sizeof(BoardConfig));
    uint8_t stored_crc[2];
    store_.read(static_cast<uint16_t>(kAddress + kImageHeaderBytes + sizeof(BoardConfig)),
                stored_crc, 2);
    uint16_t crc = crc16_ccitt(header, sizeof(header));
    crc = crc16_ccitt(reinterpret_cast<const uint8_t*>(config), sizeof(BoardConfig), crc);
    if (crc != static_cast<uint16_t>(stored_crc[0] | (stored_crc[1] << 8))) {
      result = LoadResult::kBadCrc;
    } else if (!config_valid(*config)) {
      result = LoadResult::kInvalid;
    }
  }
  if (result != LoadResult::kLoaded) default_config(config);
  return result;
}

uint8_t ConfigStore::image_byte(uint16_t offset) const {
  const uint16_t length = sizeof(BoardConfig);
  switch (offset) {
    case 0:
      return static_cast<uint8_t>(kMagic & 0xFF);
    case 1:
      return static_cast<uint8_t>(kMagic >> 8);
    case 2:
      return kLayoutVersion;
    case 3:
      return 0;
    case 4:
      return static_cast<uint8_t>(length & 0xFF);
    case 5:
      return static_cast<uint8_t>(length >> 8);
    default:
      break;
  }
  if (offset < kImageHeaderBytes + length) {
    return reinterpret_cast<const uint8_t*>(&snapshot_)[offset - kImageHeaderBytes];
  }
  return offset == kImageHeaderBytes + length ? static_cast<uint8_t>(crc_ & 0xFF)
                                              : static_cast<uint8_t>(crc_ >> 8);
}

void ConfigStore::begin_save(const BoardConfig& config) {
  snapshot_ = config;
  uint16_t crc = 0xFFFF;
  for (uint16_t i = 0; i < kImageHeaderBytes; i++) crc = detail::crc16_update(crc, image_byte(i));
  crc_ = crc16_ccitt(reinterpret_cast<const uint8_t*>(&snapshot_), sizeof(BoardConfig), crc);
  next_ = 0;
  state_ = SaveState::kWriting;
}

SaveState ConfigStore::step() {
  if (state_ != SaveState::kWriting) return SaveState::kIdle;
  if (!store_.write_ready()) return state_;
  const uint16_t total = stored_bytes();
  for (uint8_t compares = 0; compares < kComparesPerStep && next_ < total; compares++) {
    uint16_t offset = static_cast<uint16_t>((next_ + kImageHeaderBytes) % total);  // header last
    uint8_t wanted = image_byte(offset);
    uint8_t stored = 0;
    store_.read(static_cast<uint16_t>(kAddress + offset), &stored, 1);
    next_++;
    if (stored != wanted) {
      store_.start_write(static_cast<uint16_t>(kAddress + offset), wanted);
      return state_;
    }
  }
  if (next_ < total || !store_.write_ready()) return state_;
  state_ = SaveState::kIdle;
  return verify() ? SaveState::kDone : SaveState::kFailed;
}

bool ConfigStore::verify() {
  const uint16_t total = stored_bytes();
  for (uint16_t offset = 0; offset < total; offset++) {
    uint8_t stored = 0;
    store_.read(static_cast<uint16_t>(kAddress + offset), &stored, 1);
    if (stored != image_byte(offset)) return false;
  }
  return true;
}

bool ConfigStore::save(const BoardConfig& config) {
  begin_save(config);
  for (uint32_t steps = 0; steps < 100000u; steps++) {
    SaveState state = step();
    if (state != SaveState::kWriting) return state == SaveState::kDone;
  }
  return false;
}

}  // namespace pdms
