// A ROS 2 peer built on eProsima Fast DDS (the default middleware of ROS 2 Humble and Jazzy),
// to check `salon node` against it in both directions. It carries samples as their CDR bytes
// (the 4-byte encapsulation header, then the payload), as a recording holds them, under the
// DDS topic and type names ROS 2 uses (rt/imu/data, sensor_msgs::msg::dds_::Imu_).
//
//   fastdds_peer publish DOMAIN SAMPLES [best-effort]
//       Publishes every sample of the file SAMPLES at the pace of its log times, each with its
//       log time as the source timestamp. Reliable writers (best-effort ones if asked);
//       transient-local where the topic name ends in tf_static. Waits up to 10 s for each
//       topic's reader first.
//   fastdds_peer subscribe DOMAIN TOPIC TYPE OUT SECONDS
//       Reads TOPIC (reliable) for SECONDS and writes what came to OUT, in the same format.
//
// SAMPLES and OUT hold records, little-endian: u16 topic length, topic, u16 type length, type,
// i64 log time (ns), u32 payload length, payload.
//
// Build (Debian: libfastrtps-dev, libfastcdr-dev):
//   g++ -O2 -std=c++17 tools/ros2/fastdds_peer.cpp -o target/fastdds_peer -lfastrtps -lfastcdr

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>

#include <chrono>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::SerializedPayload_t;

namespace {

struct Record {
    std::string topic;
    std::string type;
    int64_t log_time_ns = 0;
    std::vector<uint8_t> cdr;
};

// A sample is its CDR bytes, header included: Fast DDS keeps the encapsulation header in the
// payload, so they go in and come out unchanged.
struct RawSample {
    std::vector<uint8_t> cdr;
};

class RawType : public TopicDataType {
public:
    explicit RawType(const std::string& name) {
        setName(name.c_str());
        m_typeSize = 16u << 20;  // the largest sample: a 1920 x 1080 rgb8 frame is 6 MB
        m_isGetKeyDefined = false;
    }
    bool serialize(void* data, SerializedPayload_t* payload) override {
        const auto* s = static_cast<RawSample*>(data);
        if (s->cdr.size() < 4 || s->cdr.size() > payload->max_size) return false;
        std::memcpy(payload->data, s->cdr.data(), s->cdr.size());
        payload->length = static_cast<uint32_t>(s->cdr.size());
        payload->encapsulation = s->cdr[1] == 1 ? CDR_LE : CDR_BE;
        return true;
    }
    bool deserialize(SerializedPayload_t* payload, void* data) override {
        auto* s = static_cast<RawSample*>(data);
        s->cdr.assign(payload->data, payload->data + payload->length);
        return true;
    }
    std::function<uint32_t()> getSerializedSizeProvider(void* data) override {
        return [data]() { return static_cast<uint32_t>(static_cast<RawSample*>(data)->cdr.size()); };
    }
    void* createData() override { return new RawSample(); }
    void deleteData(void* data) override { delete static_cast<RawSample*>(data); }
    bool getKey(void*, eprosima::fastrtps::rtps::InstanceHandle_t*, bool) override { return false; }
};

template <typename T>
bool read_le(std::istream& in, T& value) {
    uint8_t bytes[sizeof(T)];
    if (!in.read(reinterpret_cast<char*>(bytes), sizeof(T))) return false;
    uint64_t v = 0;
    for (size_t i = 0; i < sizeof(T); ++i) v |= static_cast<uint64_t>(bytes[i]) << (8 * i);
    value = static_cast<T>(v);
    return true;
}

template <typename T>
void write_le(std::ostream& out, T value) {
    const auto v = static_cast<uint64_t>(value);
    for (size_t i = 0; i < sizeof(T); ++i) out.put(static_cast<char>((v >> (8 * i)) & 0xff));
}

bool read_string(std::istream& in, std::string& s) {
    uint16_t n = 0;
    if (!read_le(in, n)) return false;
    s.resize(n);
    return static_cast<bool>(in.read(&s[0], n));
}

std::vector<Record> read_records(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot open " + path);
    std::vector<Record> records;
    Record r;
    while (read_string(in, r.topic)) {
        uint32_t n = 0;
        if (!read_string(in, r.type) || !read_le(in, r.log_time_ns) || !read_le(in, n))
            throw std::runtime_error(path + ": a record is cut short");
        r.cdr.resize(n);
        if (!in.read(reinterpret_cast<char*>(r.cdr.data()), n)) throw std::runtime_error(path + ": a payload is cut short");
        records.push_back(r);
    }
    return records;
}

void write_record(std::ostream& out, const Record& r) {
    write_le<uint16_t>(out, r.topic.size());
    out.write(r.topic.data(), r.topic.size());
    write_le<uint16_t>(out, r.type.size());
    out.write(r.type.data(), r.type.size());
    write_le<int64_t>(out, r.log_time_ns);
    write_le<uint32_t>(out, r.cdr.size());
    out.write(reinterpret_cast<const char*>(r.cdr.data()), r.cdr.size());
}

// UDP only, with large socket buffers: shared memory is Fast DDS's own, and salon speaks UDP.
DomainParticipant* join(int domain) {
    DomainParticipantQos qos;
    qos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->sendBufferSize = 16u << 20;
    udp->receiveBufferSize = 16u << 20;
    qos.transport().user_transports.push_back(udp);
    qos.transport().send_socket_buffer_size = 16u << 20;
    qos.transport().listen_socket_buffer_size = 16u << 20;
    auto* p = DomainParticipantFactory::get_instance()->create_participant(domain, qos);
    if (p == nullptr) throw std::runtime_error("cannot join DDS domain " + std::to_string(domain));
    return p;
}

Topic* topic_of(DomainParticipant* p, const std::string& topic, const std::string& type) {
    TypeSupport support(new RawType(type));
    if (support.register_type(p) != ReturnCode_t::RETCODE_OK && p->find_type(type).empty())
        throw std::runtime_error("cannot register type " + type);
    auto* t = p->create_topic(topic, type, TOPIC_QOS_DEFAULT);
    if (t == nullptr) throw std::runtime_error("cannot create topic " + topic);
    return t;
}

int publish(int domain, const std::string& path, bool best_effort) {
    const auto records = read_records(path);
    if (records.empty()) throw std::runtime_error(path + " holds no sample");
    auto* participant = join(domain);
    auto* publisher = participant->create_publisher(PUBLISHER_QOS_DEFAULT);
    std::map<std::string, DataWriter*> writers;
    for (const auto& r : records) {
        if (writers.count(r.topic)) continue;
        DataWriterQos qos = DATAWRITER_QOS_DEFAULT;
        qos.reliability().kind = best_effort ? BEST_EFFORT_RELIABILITY_QOS : RELIABLE_RELIABILITY_QOS;
        const bool is_static = r.topic.size() >= 9 && r.topic.compare(r.topic.size() - 9, 9, "tf_static") == 0;
        qos.durability().kind = is_static ? TRANSIENT_LOCAL_DURABILITY_QOS : VOLATILE_DURABILITY_QOS;
        qos.history().kind = KEEP_LAST_HISTORY_QOS;
        qos.history().depth = 50;
        qos.publish_mode().kind = ASYNCHRONOUS_PUBLISH_MODE;  // fragments large samples
        qos.endpoint().history_memory_policy = eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
        auto* w = publisher->create_datawriter(topic_of(participant, r.topic, r.type), qos);
        if (w == nullptr) throw std::runtime_error("cannot create a writer for " + r.topic);
        writers[r.topic] = w;
    }
    // Each topic's reader found, or 10 s gone.
    const auto waited = std::chrono::steady_clock::now();
    for (auto& [topic, w] : writers) {
        PublicationMatchedStatus status;
        while (w->get_publication_matched_status(status) == ReturnCode_t::RETCODE_OK && status.current_count == 0 &&
               std::chrono::steady_clock::now() - waited < std::chrono::seconds(10))
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
    const auto started = std::chrono::steady_clock::now();
    const int64_t first = records.front().log_time_ns;
    std::map<std::string, size_t> published;
    for (const auto& r : records) {
        std::this_thread::sleep_until(started + std::chrono::nanoseconds(r.log_time_ns - first));
        RawSample sample{r.cdr};
        const eprosima::fastrtps::Time_t stamp(static_cast<int32_t>(r.log_time_ns / 1000000000),
                                               static_cast<uint32_t>(r.log_time_ns % 1000000000));
        if (writers[r.topic]->write_w_timestamp(&sample, eprosima::fastrtps::rtps::c_InstanceHandle_Unknown, stamp) ==
            ReturnCode_t::RETCODE_OK)
            ++published[r.topic];
    }
    std::this_thread::sleep_for(std::chrono::seconds(2));  // the last samples out
    for (const auto& [topic, n] : published) std::cout << topic << " " << n << "\n";
    participant->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(participant);
    return 0;
}

int subscribe(int domain, const std::string& topic, const std::string& type, const std::string& out_path,
              double seconds) {
    auto* participant = join(domain);
    auto* subscriber = participant->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
    DataReaderQos qos = DATAREADER_QOS_DEFAULT;
    qos.reliability().kind = RELIABLE_RELIABILITY_QOS;
    qos.history().kind = KEEP_LAST_HISTORY_QOS;
    qos.history().depth = 100;
    qos.endpoint().history_memory_policy = eprosima::fastrtps::rtps::DYNAMIC_REUSABLE_MEMORY_MODE;
    auto* reader = subscriber->create_datareader(topic_of(participant, topic, type), qos);
    if (reader == nullptr) throw std::runtime_error("cannot create a reader for " + topic);
    std::ofstream out(out_path, std::ios::binary);
    if (!out) throw std::runtime_error("cannot write " + out_path);
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    size_t received = 0;
    while (std::chrono::steady_clock::now() < until) {
        RawSample sample;
        SampleInfo info;
        if (reader->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK) {
            if (!info.valid_data) continue;
            write_record(out, Record{topic, type, info.source_timestamp.to_ns(), sample.cdr});
            ++received;
        } else {
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
    }
    out.close();
    std::cout << topic << " " << received << "\n";
    participant->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(participant);
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    try {
        const std::string mode = argc > 1 ? argv[1] : "";
        if (mode == "publish" && (argc == 4 || (argc == 5 && std::string(argv[4]) == "best-effort")))
            return publish(std::stoi(argv[2]), argv[3], argc == 5);
        if (mode == "subscribe" && argc == 7)
            return subscribe(std::stoi(argv[2]), argv[3], argv[4], argv[5], std::stod(argv[6]));
        std::cerr << "usage: fastdds_peer publish DOMAIN SAMPLES [best-effort]\n"
                     "       fastdds_peer subscribe DOMAIN TOPIC TYPE OUT SECONDS\n";
        return 2;
    } catch (const std::exception& e) {
        std::cerr << "fastdds_peer: " << e.what() << "\n";
        return 1;
    }
}
