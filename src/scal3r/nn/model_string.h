// A parser for the model-constructor strings stored in checkpoints (`args.model`), e.g.
//   ARCroco3DStereo(ARCroco3DStereoConfig(state_size=768, img_size=(512, 512),
//                   depth_mode=('exp', -inf, inf), head_type='dpt', landscape_only=False))
// It reads the Python literal/call syntax only (ints, floats incl. inf/nan, strings, tuples,
// lists, True/False/None, names, nested calls with positional and keyword arguments) and never
// evaluates anything.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

namespace scal3r {
namespace nn {

struct PyValue {
  enum class Kind { kNone, kBool, kInt, kFloat, kString, kName, kTuple, kList, kCall };
  Kind kind = Kind::kNone;
  bool bool_value = false;
  long long int_value = 0;
  double float_value = 0.0;
  std::string text;             // kString, kName, kCall (the callee name)
  std::vector<PyValue> items;   // kTuple, kList, kCall (positional arguments)
  std::vector<std::pair<std::string, PyValue>> kwargs;  // kCall

  // Keyword argument `name` of a call, or nullptr.
  const PyValue* Kwarg(const std::string& name) const;
  // Numeric value (ints and floats); throws scal3r::Error naming `what` otherwise.
  double AsDouble(const std::string& what) const;
  long long AsInt(const std::string& what) const;
  std::string AsString(const std::string& what) const;
  bool AsBool(const std::string& what) const;
};

// Parses `text`; throws scal3r::Error with the position of the first syntax error.
PyValue ParsePyExpression(const std::string& text);

// The keyword arguments of the innermost call that has any (for "Model(Config(a=1, b=2))" the
// config's), merged so that inner calls win. Throws for non-call input.
std::map<std::string, PyValue> ConstructorKwargs(const PyValue& call);

}  // namespace nn
}  // namespace scal3r
