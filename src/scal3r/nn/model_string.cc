#include "scal3r/nn/model_string.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <limits>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

class Parser {
 public:
  explicit Parser(const std::string& text) : text_(text) {}

  PyValue ParseAll() {
    PyValue value = Expression();
    Skip();
    SCAL3R_THROW_CHECK(pos_ == text_.size())
        << "model string: unexpected '" << text_[pos_] << "' at position " << pos_;
    return value;
  }

 private:
  void Skip() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
  }
  bool Peek(char c) {
    Skip();
    return pos_ < text_.size() && text_[pos_] == c;
  }
  void Expect(char c) {
    SCAL3R_THROW_CHECK(Peek(c)) << "model string: expected '" << c << "' at position " << pos_
                                << " in: " << text_;
    ++pos_;
  }
  [[noreturn]] void Fail(const std::string& what) {
    SCAL3R_THROW() << "model string: " << what << " at position " << pos_ << " in: " << text_;
  }

  PyValue Expression() {
    SCAL3R_THROW_CHECK(++depth_ < 64) << "model string nested too deeply";
    Skip();
    SCAL3R_THROW_CHECK(pos_ < text_.size()) << "model string ends early: " << text_;
    PyValue value;
    const char c = text_[pos_];
    if (c == '\'' || c == '"') {
      value = String();
    } else if (c == '(' || c == '[') {
      value = Sequence();
    } else if (std::isdigit(static_cast<unsigned char>(c)) || c == '-' || c == '+' || c == '.') {
      value = Number();
    } else if (std::isalpha(static_cast<unsigned char>(c)) || c == '_') {
      value = NameOrCall();
    } else {
      Fail(std::string("unexpected '") + c + "'");
    }
    --depth_;
    return value;
  }

  PyValue String() {
    const char quote = text_[pos_++];
    PyValue value;
    value.kind = PyValue::Kind::kString;
    while (pos_ < text_.size() && text_[pos_] != quote) {
      char c = text_[pos_++];
      if (c == '\\' && pos_ < text_.size()) {
        const char e = text_[pos_++];
        c = e == 'n' ? '\n' : e == 't' ? '\t' : e;
      }
      value.text.push_back(c);
    }
    if (pos_ >= text_.size()) Fail("unterminated string");
    ++pos_;
    return value;
  }

  PyValue Sequence() {
    const char open = text_[pos_++];
    const char close = open == '(' ? ')' : ']';
    PyValue value;
    value.kind = open == '(' ? PyValue::Kind::kTuple : PyValue::Kind::kList;
    bool trailing_comma = false;
    while (!Peek(close)) {
      value.items.push_back(Expression());
      trailing_comma = false;
      if (Peek(',')) {
        ++pos_;
        trailing_comma = true;
      } else {
        break;
      }
    }
    Expect(close);
    // "(x)" is just x; "(x,)" is a one-tuple.
    if (open == '(' && value.items.size() == 1 && !trailing_comma) return value.items[0];
    return value;
  }

  PyValue Number() {
    const size_t start = pos_;
    if (text_[pos_] == '-' || text_[pos_] == '+') {
      const bool negative = text_[pos_] == '-';
      ++pos_;
      Skip();
      if (text_.compare(pos_, 3, "inf") == 0) {
        pos_ += 3;
        PyValue value;
        value.kind = PyValue::Kind::kFloat;
        value.float_value = negative ? -std::numeric_limits<double>::infinity()
                                     : std::numeric_limits<double>::infinity();
        return value;
      }
    }
    while (pos_ < text_.size() &&
           (std::isalnum(static_cast<unsigned char>(text_[pos_])) || text_[pos_] == '.' ||
            ((text_[pos_] == '-' || text_[pos_] == '+') &&
             (text_[pos_ - 1] == 'e' || text_[pos_ - 1] == 'E')))) {
      ++pos_;
    }
    std::string token = text_.substr(start, pos_ - start);
    token.erase(std::remove_if(token.begin(), token.end(), ::isspace), token.end());
    PyValue value;
    char* end = nullptr;
    if (token.find_first_of(".eE") == std::string::npos) {
      value.kind = PyValue::Kind::kInt;
      value.int_value = std::strtoll(token.c_str(), &end, 10);
    } else {
      value.kind = PyValue::Kind::kFloat;
      value.float_value = std::strtod(token.c_str(), &end);
    }
    if (end == nullptr || *end != '\0' || token.empty() || token == "-" || token == "+") {
      Fail("bad number '" + token + "'");
    }
    return value;
  }

  PyValue NameOrCall() {
    const size_t start = pos_;
    while (pos_ < text_.size() && (std::isalnum(static_cast<unsigned char>(text_[pos_])) ||
                                   text_[pos_] == '_' || text_[pos_] == '.')) {
      ++pos_;
    }
    const std::string name = text_.substr(start, pos_ - start);
    PyValue value;
    if (Peek('(')) {
      ++pos_;
      value.kind = PyValue::Kind::kCall;
      value.text = name;
      while (!Peek(')')) {
        // keyword argument?
        Skip();
        size_t save = pos_;
        size_t k = pos_;
        while (k < text_.size() && (std::isalnum(static_cast<unsigned char>(text_[k])) || text_[k] == '_')) ++k;
        size_t after = k;
        while (after < text_.size() && std::isspace(static_cast<unsigned char>(text_[after]))) ++after;
        if (k > save && after < text_.size() && text_[after] == '=' &&
            (after + 1 >= text_.size() || text_[after + 1] != '=')) {
          const std::string key = text_.substr(save, k - save);
          pos_ = after + 1;
          value.kwargs.emplace_back(key, Expression());
        } else {
          value.items.push_back(Expression());
        }
        if (Peek(',')) {
          ++pos_;
        } else {
          break;
        }
      }
      Expect(')');
      return value;
    }
    if (name == "True" || name == "False") {
      value.kind = PyValue::Kind::kBool;
      value.bool_value = name == "True";
    } else if (name == "None") {
      value.kind = PyValue::Kind::kNone;
    } else if (name == "inf" || name == "nan") {
      value.kind = PyValue::Kind::kFloat;
      value.float_value = name == "inf" ? std::numeric_limits<double>::infinity()
                                        : std::numeric_limits<double>::quiet_NaN();
    } else {
      value.kind = PyValue::Kind::kName;
      value.text = name;
    }
    return value;
  }

  const std::string& text_;
  size_t pos_ = 0;
  int depth_ = 0;
};

}  // namespace

const PyValue* PyValue::Kwarg(const std::string& name) const {
  for (const auto& [key, value] : kwargs) {
    if (key == name) return &value;
  }
  return nullptr;
}

double PyValue::AsDouble(const std::string& what) const {
  if (kind == Kind::kInt) return static_cast<double>(int_value);
  if (kind == Kind::kFloat) return float_value;
  SCAL3R_THROW() << "model string: " << what << " must be a number";
}

long long PyValue::AsInt(const std::string& what) const {
  SCAL3R_THROW_CHECK(kind == Kind::kInt) << "model string: " << what << " must be an integer";
  return int_value;
}

std::string PyValue::AsString(const std::string& what) const {
  SCAL3R_THROW_CHECK(kind == Kind::kString) << "model string: " << what << " must be a string";
  return text;
}

bool PyValue::AsBool(const std::string& what) const {
  SCAL3R_THROW_CHECK(kind == Kind::kBool) << "model string: " << what << " must be True or False";
  return bool_value;
}

PyValue ParsePyExpression(const std::string& text) { return Parser(text).ParseAll(); }

std::map<std::string, PyValue> ConstructorKwargs(const PyValue& call) {
  SCAL3R_THROW_CHECK(call.kind == PyValue::Kind::kCall)
      << "model string is not a constructor call";
  std::map<std::string, PyValue> kwargs;
  for (const auto& [key, value] : call.kwargs) kwargs[key] = value;
  for (const PyValue& arg : call.items) {
    if (arg.kind == PyValue::Kind::kCall) {
      for (const auto& [key, value] : ConstructorKwargs(arg)) kwargs[key] = value;
    }
  }
  return kwargs;
}

}  // namespace nn
}  // namespace scal3r
