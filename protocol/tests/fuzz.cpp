// Fuzz driver for the C++ FrameDecoder (run by ctest under ASan/UBSan with a fixed seed).
// GIVEN N inputs of five kinds (random bytes, valid frames with bit flips, byte-level mutations,
// frames glued with garbage, and authentic frames: a valid CRC around a random or mutated payload
// of any message, so every payload decoder sees arbitrary lengths and values) WHEN each is pushed
// into one long-lived decoder, followed by 0x00 and a probe frame, THEN nothing crashes or reads
// out of bounds (the sanitizers), every delivered frame is canonical (decoding and re-encoding it
// gives the same bytes), an authentic frame is delivered exactly when check_payload() accepts it
// and is otherwise counted as a bad payload, the probe frame after every input is decoded
// (resync), and corrupted frames are accepted no more often than a 16-bit CRC allows.
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "pdms_protocol.h"

namespace {

struct Rng {
  uint64_t state;
  uint32_t next() {
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return static_cast<uint32_t>(state >> 32);
  }
  uint32_t below(uint32_t n) { return next() % n; }
};

size_t make_valid_frame(Rng* rng, uint8_t* out) {
  const uint8_t seq = static_cast<uint8_t>(rng->next());
  switch (rng->below(5)) {
    case 0: {
      pdms::Telemetry t{};
      t.timestamp_us = rng->next();
      t.sample_seq = rng->next();
      t.channel_mask = static_cast<uint8_t>(rng->next());
      t.fault_flags = static_cast<uint16_t>(rng->next() & pdms::kFaultFlagsAll);
      for (int i = 0; i < 8; ++i) {
        t.mean_milli[i] = static_cast<int16_t>(rng->next());
        t.min_milli[i] = static_cast<int16_t>(rng->next());
        t.max_milli[i] = static_cast<int16_t>(rng->next());
      }
      return pdms::encode(t, seq, out, pdms::kMaxFrameBytes);
    }
    case 1: {
      pdms::Ack a{};
      a.request_id = static_cast<uint16_t>(rng->next());
      a.command_id = static_cast<uint8_t>(rng->next());
      return pdms::encode(a, seq, out, pdms::kMaxFrameBytes);
    }
    case 2: {
      pdms::SetRelays s{};
      s.request_id = static_cast<uint16_t>(rng->next());
      s.relay_mask = static_cast<uint8_t>(rng->next());
      s.relay_state = static_cast<uint8_t>(rng->next());
      return pdms::encode(s, seq, out, pdms::kMaxFrameBytes);
    }
    case 3: {
      pdms::Status s{};
      s.uptime_ms = rng->next();
      s.rx_frames_ok = rng->next();
      s.tx_dropped = rng->next() & 0xFF;
      s.link_state = static_cast<pdms::LinkState>(rng->below(3));
      return pdms::encode(s, seq, out, pdms::kMaxFrameBytes);
    }
    default: {
      pdms::DeviceInfo d{};
      d.protocol_version = pdms::kProtocolVersion;
      d.definition_hash = pdms::kDefinitionHash;
      d.channel_count = static_cast<uint8_t>(rng->below(9));
      const size_t len = rng->below(pdms::kNameBytes + 1);
      for (size_t i = 0; i < len; ++i) d.board_name[i] = static_cast<char>(0x20 + rng->below(95));
      return pdms::encode(d, seq, out, pdms::kMaxFrameBytes);
    }
  }
}

// An authentic frame (CRC with the message's CRC_EXTRA) around a payload that is random, or a valid
// payload with one byte changed and/or its length off by one. Returns the frame length; *accept
// says whether check_payload() accepts the payload.
size_t make_authentic_frame(Rng* rng, uint8_t* out, bool* accept) {
  uint8_t crc_extra = 0;
  pdms::Direction direction = pdms::Direction::kHostToBoard;
  uint8_t id = 0;
  do {
    id = static_cast<uint8_t>(rng->next());
  } while (!pdms::detail::message_info(id, &crc_extra, &direction));
  uint8_t payload[pdms::kMaxPayloadBytes] = {};
  size_t length = 0;
  if (rng->below(2) == 0) {
    length = rng->below(pdms::kMaxPayloadBytes + 1);
    for (size_t i = 0; i < length; ++i) payload[i] = static_cast<uint8_t>(rng->next());
  } else {
    // A valid frame's payload, taken back out of a scratch decoder.
    uint8_t frame[pdms::kMaxFrameBytes];
    const size_t n = make_valid_frame(rng, frame);
    pdms::FrameDecoder scratch;
    for (size_t i = 0; i < n; ++i) scratch.push(frame[i]);
    id = scratch.raw_msg_id();
    pdms::detail::message_info(id, &crc_extra, &direction);
    length = scratch.payload_length();
    std::memcpy(payload, scratch.payload(), length);
    if (length > 0 && rng->below(2) == 0) {
      const size_t at = rng->below(static_cast<uint32_t>(length));
      payload[at] = static_cast<uint8_t>(payload[at] ^ (1u << rng->below(8)));
    }
    const uint32_t resize = rng->below(4);
    if (resize == 0 && length > 0) --length;
    if (resize == 1 && length < pdms::kMaxPayloadBytes)
      payload[length++] = static_cast<uint8_t>(rng->next());
  }
  *accept = pdms::check_payload(id, payload, length) == pdms::PayloadStatus::kOk;
  pdms::detail::FrameWriter w(out, crc_extra, id, static_cast<uint8_t>(rng->next()));
  for (size_t i = 0; i < length; ++i) w.u8(payload[i]);
  return w.finish();
}

struct Stats {
  unsigned long inputs = 0;
  unsigned long authentic = 0;
  unsigned long authentic_accepted = 0;
  unsigned long authentic_mismatches = 0;
  unsigned long bytes = 0;
  unsigned long delivered = 0;
  unsigned long flipped = 0;
  unsigned long flipped_accepted = 0;
  unsigned long noncanonical = 0;
  unsigned long resync_failures = 0;
};

// Pushes data into the decoder; checks every delivered frame is canonical. Returns the frames whose
// delimiter came before index limit, and sets *last_event to the event of the final byte.
unsigned long push_all(pdms::FrameDecoder* decoder, const uint8_t* data, size_t size, size_t limit,
                       Stats* stats, pdms::FrameDecoder::Event* last_event) {
  unsigned long frames = 0;
  size_t start = 0;
  pdms::FrameDecoder::Event event = pdms::FrameDecoder::Event::kNone;
  for (size_t i = 0; i < size; ++i) {
    event = decoder->push(data[i]);
    if (event == pdms::FrameDecoder::Event::kFrame) {
      if (i <= limit) ++frames;
      uint8_t again[pdms::kMaxFrameBytes];
      const size_t n =
          pdms::reencode_frame(decoder->raw_msg_id(), decoder->seq(), decoder->payload(),
                               decoder->payload_length(), again, sizeof again);
      if (n != i + 1 - start || std::memcmp(again, data + start, n) != 0) ++stats->noncanonical;
    }
    if (data[i] == 0) start = i + 1;
  }
  *last_event = event;
  return frames;
}

}  // namespace

int main(int argc, char** argv) {
  unsigned long inputs = 1000000;
  uint64_t seed = 1;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--inputs") == 0) inputs = std::strtoul(argv[i + 1], nullptr, 10);
    if (std::strcmp(argv[i], "--seed") == 0) seed = std::strtoull(argv[i + 1], nullptr, 10);
  }
  Rng rng{seed * 0x9E3779B97F4A7C15ULL + 1};
  pdms::FrameDecoder decoder;
  Stats stats;
  uint8_t probe[pdms::kMaxFrameBytes + 1];
  probe[0] = 0;
  pdms::Ack probe_msg{};
  probe_msg.request_id = 0xABCD;
  const size_t probe_size = 1 + pdms::encode(probe_msg, 0, probe + 1, pdms::kMaxFrameBytes);
  uint8_t input[5 * pdms::kMaxFrameBytes + 64];
  for (unsigned long n = 0; n < inputs; ++n) {
    size_t size = 0;
    bool corrupted_frame = false;
    bool authentic = false;
    bool authentic_accept = false;
    switch (n % 5) {
      case 0: {  // random bytes; zeros rare enough that long runs (overruns) happen
        size = rng.below(4 * pdms::kMaxFrameBytes);
        for (size_t i = 0; i < size; ++i) {
          const uint32_t r = rng.next();
          input[i] = (r & 0x3F) == 0 ? 0 : static_cast<uint8_t>(r >> 8);
        }
        break;
      }
      case 1: {  // a valid frame with 1..3 bit flips (delimiter kept)
        uint8_t original[pdms::kMaxFrameBytes];
        size = make_valid_frame(&rng, input);
        std::memcpy(original, input, size);
        const uint32_t flips = 1 + rng.below(3);
        for (uint32_t f = 0; f < flips; ++f) {
          const size_t at = rng.below(static_cast<uint32_t>(size - 1));
          input[at] = static_cast<uint8_t>(input[at] ^ (1u << rng.below(8)));
        }
        corrupted_frame = std::memcmp(original, input, size) != 0;
        break;
      }
      case 2: {  // byte-level mutation: replace, insert, delete or truncate
        size = make_valid_frame(&rng, input);
        const size_t at = rng.below(static_cast<uint32_t>(size));
        switch (rng.below(4)) {
          case 0:
            input[at] = static_cast<uint8_t>(rng.next());
            break;
          case 1:
            std::memmove(input + at + 1, input + at, size - at);
            input[at] = static_cast<uint8_t>(rng.next());
            ++size;
            break;
          case 2:
            std::memmove(input + at, input + at + 1, size - at - 1);
            --size;
            break;
          default:
            size = at;
            break;
        }
        break;
      }
      case 3: {  // an authentic frame around a random or mutated payload
        size = make_authentic_frame(&rng, input, &authentic_accept);
        authentic = true;
        break;
      }
      default: {  // valid frames glued together with garbage in between
        size = 0;
        const uint32_t parts = 1 + rng.below(3);
        for (uint32_t p = 0; p < parts; ++p) {
          const uint32_t garbage = rng.below(8);
          for (uint32_t g = 0; g < garbage; ++g) input[size++] = static_cast<uint8_t>(rng.next());
          size += make_valid_frame(&rng, input + size);
        }
        break;
      }
    }
    stats.inputs++;
    stats.bytes += size;
    // The probe's leading 0x00 ends whatever the input left open: frames up to it belong to the
    // input.
    std::memcpy(input + size, probe, probe_size);
    pdms::FrameDecoder::Event last = pdms::FrameDecoder::Event::kNone;
    const unsigned long frames = push_all(&decoder, input, size + probe_size, size, &stats, &last);
    stats.delivered += frames;
    if (authentic) {
      ++stats.authentic;
      stats.authentic_accepted += frames;
      if (frames != (authentic_accept ? 1u : 0u)) ++stats.authentic_mismatches;
    }
    if (corrupted_frame) {
      ++stats.flipped;
      if (frames > 0) ++stats.flipped_accepted;
    }
    if (last != pdms::FrameDecoder::Event::kFrame || decoder.seq() != 0 ||
        decoder.msg_id() != pdms::MsgId::kAck) {
      ++stats.resync_failures;
    }
  }
  const pdms::DecoderCounters& c = decoder.counters();
  std::printf(
      "pdms_fuzz: inputs=%lu bytes=%lu delivered=%lu flipped=%lu flipped_accepted=%lu "
      "noncanonical=%lu resync_failures=%lu authentic=%lu authentic_accepted=%lu "
      "authentic_mismatches=%lu | frames_ok=%lu cobs=%lu short=%lu overruns=%lu unknown=%lu "
      "crc=%lu "
      "version=%lu "
      "payload=%lu\n",
      stats.inputs, stats.bytes, stats.delivered, stats.flipped, stats.flipped_accepted,
      stats.noncanonical, stats.resync_failures, stats.authentic, stats.authentic_accepted,
      stats.authentic_mismatches, static_cast<unsigned long>(c.frames_ok),
      static_cast<unsigned long>(c.cobs_errors), static_cast<unsigned long>(c.short_frames),
      static_cast<unsigned long>(c.overruns), static_cast<unsigned long>(c.unknown_ids),
      static_cast<unsigned long>(c.crc_errors), static_cast<unsigned long>(c.bad_version),
      static_cast<unsigned long>(c.bad_payload));
  // A 16-bit CRC lets through about 1 in 65536 corrupted frames that reach it; allow 1 in 10000.
  // Authentic frames must take both paths often: accepted (canonical) and bad payload.
  const bool ok =
      stats.noncanonical == 0 && stats.resync_failures == 0 &&
      stats.flipped_accepted * 10000 <= stats.flipped && c.overruns > 0 && c.crc_errors > 0 &&
      c.cobs_errors > 0 && c.unknown_ids > 0 && stats.authentic_mismatches == 0 &&
      stats.authentic_accepted * 10 > stats.authentic && c.bad_payload * 10 > stats.authentic;
  if (!ok) std::printf("pdms_fuzz: FAILED\n");
  return ok ? 0 : 1;
}
