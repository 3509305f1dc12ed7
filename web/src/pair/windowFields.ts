// The numeric <x, y, width, height> fields of one crop window, kept in sync with its model
// both ways: typing sets the model (when the text is a window), any other change of the
// model rewrites the fields; the reason a window cannot be submitted is shown below them.
import { parseWindowFields, windowFieldText, type WindowFields } from "../image/window";
import type { WindowModel } from "../image/windowModel";
import { h } from "../ui/dom";

const NAMES = ["x", "y", "width", "height"] as const;

/** The fields of ``model`` (ids ``<side>-x`` ...), appended to ``container``. */
export function windowFields(container: HTMLElement, side: string, model: WindowModel): void {
  const inputs = Object.fromEntries(NAMES.map((name) => [name, h("input", {
    type: "number", id: `${side}-${name}`, name: `${side}-${name}`, step: "1", inputmode: "numeric",
    "aria-label": `${model.label} ${name} (pixels)`, "aria-describedby": `${side}-problem`,
  })])) as Record<(typeof NAMES)[number], HTMLInputElement>;
  const problem = h("p", { class: "problem", id: `${side}-problem`, "aria-live": "polite" });
  container.append(h("div", { class: "window-fields" },
    ...NAMES.map((name) => h("div", { class: "field" }, h("label", { for: inputs[name].id }, name), inputs[name]))), problem);

  const showProblem = (text: string | null) => {
    problem.textContent = text ?? "";
    for (const input of Object.values(inputs)) input.setAttribute("aria-invalid", text ? "true" : "false");
  };
  const onInput = () => {
    const text = Object.fromEntries(NAMES.map((name) => [name, inputs[name].value])) as unknown as WindowFields;
    const parsed = parseWindowFields(text);
    if ("error" in parsed) {
      showProblem(`${model.label}: ${parsed.error}`);
      return;
    }
    model.set(parsed.window, "fields");
    showProblem(model.problem());
  };
  for (const input of Object.values(inputs)) input.addEventListener("input", onInput);
  model.onChange((window, origin) => {
    if (origin !== "fields") {
      const text = window ? windowFieldText(window) : { x: "", y: "", width: "", height: "" };
      for (const name of NAMES) inputs[name].value = text[name];
    }
    showProblem(window ? model.problem() : null);
  });
}
