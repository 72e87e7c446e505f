// Compiled by ctest with avr-g++ -std=gnu++11 -fno-exceptions for the ATmega2560: the generated
// header must build there without warnings, using every codec entry point the firmware needs.
#include "pdms_protocol.h"

volatile uint8_t sink;
pdms::FrameDecoder decoder;

int main() {
  uint8_t out[pdms::kMaxFrameBytes];
  pdms::Telemetry telemetry{};
  telemetry.channel_mask = 0xFF;
  sink = static_cast<uint8_t>(pdms::encode(telemetry, 1, out, sizeof out));
  pdms::Nak nak{};
  nak.result = pdms::ResultCode::kOutOfRange;
  const size_t length = pdms::encode(nak, 2, out, sizeof out);
  for (size_t i = 0; i < length; ++i) {
    if (decoder.push(out[i]) != pdms::FrameDecoder::Event::kFrame) continue;
    if (decoder.msg_id() == pdms::MsgId::kSetRelays) {
      pdms::SetRelays command;
      uint8_t bad_field = pdms::kNoField;
      sink = static_cast<uint8_t>(
          pdms::decode(decoder.payload(), decoder.payload_length(), &command, &bad_field));
    }
  }
  sink = static_cast<uint8_t>(decoder.counters().crc_errors);
  return 0;
}
